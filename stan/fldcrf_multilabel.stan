// Multi-label FLDCRF (Neogi et al., IEEE T-ITS, section IV-B), L >= 1 layers, layer l
// with its own label alphabet of K[l] labels and N[l] hidden states per label
// (S[l] = K[l] N[l] states, label-major blocks). Definitions: docs/fldcrf-model.md.
//
//   phi_t(h_{t-1}, h_t) = sum_l W_l[h_l,t] . x_t[C_l] + b_l[h_l,t]        (state)
//                       + sum_{l<m} B_lm[h_l,t, h_m,t]                      (influence)
//                       + [t > 1] sum_l A_l[h_l,t-1, h_l,t]                 (transition)
//   log P(y | x) = log sum_{h: label(h_l,t) = y_l,t for all l, t} exp(sum_t phi_t) - log Z
//   Z sums over every joint state (prod(S) per frame): in the multi-label model that is
//   exactly the set of all label tuples, so sum_y P(y | x) = 1.
//   target = sum_n w_n log P(y_n | x_n) + Gaussian prior kernel (w_n = 1 by default)
//
// Prior: theta ~ normal(0, sqrt(sigma2[group])) independently, a proper prior; target
// gets its kernel -theta^2 / (2 sigma2) (the constant does not depend on theta), so
// optimize gives the penalised MAP (the training objective) and sample the posterior.
//
// The sums over paths and their exact gradient are the C++ function fldcrf_log_lik
// (fldcrf_likelihood.hpp, the user header); fldcrf_multilabel_reference.stan computes
// the same log density with a forward algorithm written in Stan.
// user_header: fldcrf_likelihood.hpp
functions {
#include fldcrf_common.stanfunctions

  /* sum_n w_n log P(y_n | x_n) with the state potentials [W_l, b_l] [x_t[C_l]; 1] of
     every layer (xt1: layer_inputs_with_ones), the influence potential psi of every joint
     state and the transitions; sums over the clamp paths and over the partition space
     with forward-backward, on n_threads threads. See fldcrf_likelihood.hpp. */
  real fldcrf_log_lik(matrix xt1, vector emission, vector bias, array[] int S,
                      array[] int n_inputs, vector psi, vector transition, array[] int T,
                      vector weight, array[] int space, array[,] int clamp_sets,
                      array[] int clamp_of, int n_threads);
}

data {
  int<lower=1> L;                          // hidden layers
  array[L] int<lower=2> K;                 // labels of each layer
  array[L] int<lower=1> N;                 // hidden states per label, per layer
  int<lower=1> D;                          // input features
  int<lower=1> n_seq;                      // sequences
  array[n_seq] int<lower=1> T;             // frames per sequence
  int<lower=1> F;                          // frames in total (sum(T))
  matrix[F, D] X;                          // frames of all sequences, packed
  array[F, L] int<lower=1> y;              // label of each layer at each frame
  array[L] int<lower=1, upper=D> n_inputs; // |C_l|: input columns seen by layer l
  array[sum(n_inputs)] int<lower=1, upper=D> inputs;  // C_1, C_2, ... packed
  vector<lower=0>[4] sigma2;               // prior variances: emission, bias, transition,
                                           // influence
  vector<lower=0>[n_seq] seq_weight;       // w_n: objective sum_n w_n log P(y_n | x_n)
  int<lower=1> n_threads;                  // threads the likelihood's sums run on
}

transformed data {
  if (sum(T) != F) {
    reject("sum(T) = ", sum(T), " but F = ", F);
  }
  check_prior_variances(sigma2);
  array[L] int S;
  for (l in 1:L) {
    S[l] = K[l] * N[l];
  }
  for (f in 1:F) {
    for (l in 1:L) {
      if (y[f, l] > K[l]) {
        reject("y[", f, ", ", l, "] = ", y[f, l], " but layer ", l, " has ", K[l],
               " labels");
      }
    }
  }
  int n_emission = 0;
  for (l in 1:L) {
    n_emission += S[l] * n_inputs[l];
  }
  int n_influence = 0;
  for (l in 1:(L - 1)) {
    for (m in (l + 1):L) {
      n_influence += S[l] * S[m];
    }
  }
  matrix[sum(n_inputs) + L, F] xt1 = layer_inputs_with_ones(X, linspaced_int_array(F, 1, F),
                                                            n_inputs, inputs);
  // clamp sets: the prod(N) joint states of every label tuple (tuple index: layer 1
  // fastest), and the tuple of every frame
  array[prod(K), prod(N)] int tuple_rows;
  {
    array[L, prod(K)] int tuples = joint_digits(K);
    for (c in 1:prod(K)) {
      tuple_rows[c] = label_tuple_rows(tuples[, c], K, N);
    }
  }
  array[F] int tuple_of;
  for (f in 1:F) {
    int c = 1;
    int stride = 1;
    for (l in 1:L) {
      c += (y[f, l] - 1) * stride;
      stride *= K[l];
    }
    tuple_of[f] = c;
  }
  array[prod(S)] int space = linspaced_int_array(prod(S), 1, prod(S));
}

parameters {
  vector[n_emission] emission;             // W_l (S_l x |C_l|), column-major, l = 1..L
  vector[sum(S)] bias;                     // b_l
  vector[sum_of_squares(S)] transition;    // A_l (S_l x S_l) [from, to], column-major
  vector[n_influence] influence;           // B_lm (S_l x S_m), pairs l < m in order
}

model {
  target += gaussian_prior_kernel(emission, bias, transition, influence, sigma2);
  target += fldcrf_log_lik(xt1, emission, bias, S, n_inputs, influence_potential(influence, S),
                           transition, T, seq_weight, space, tuple_rows, tuple_of, n_threads);
}

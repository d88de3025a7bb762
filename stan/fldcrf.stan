// FLDCRF: Factored Latent-Dynamic Conditional Random Field (Neogi et al., IEEE T-ITS),
// single-label model, L >= 1 layers. Every definition follows docs/fldcrf-model.md:
//
//   phi_t(h_{t-1}, h_t) = sum_l W_l[h_l,t] . x_t[C_l] + b_l[h_l,t]        (state)
//                       + sum_{l<m} B_lm[h_l,t, h_m,t]                      (influence)
//                       + [t > 1] sum_l A_l[h_l,t-1, h_l,t]                 (transition)
//   target = sum_n w_n log P(y_n | x_n) - sum_theta theta^2 / (2 sigma^2)  (per group;
//            sequence weights w_n >= 0, all 1 by default)
//
// Layer l has K labels x N[l] hidden states, S[l] = K N[l]; state s (1-based) of a layer
// belongs to label (s - 1) %/% N[l] + 1. The partition space is every joint state
// (partition = 1, the paper's Z) or the label-consistent ones (partition = 2: the union
// of the K label blocks, every layer in the same label); the numerator clamps frame f to
// the prod(N) joint states of label block y[f].
//
// The forward-backward sums over paths and their exact gradient (expected sufficient
// statistics) are the C++ function fldcrf_log_lik (fldcrf_likelihood.hpp, the user
// header); fldcrf_reference.stan computes the same log density with a forward algorithm
// written in Stan, which the tests hold this program to.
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
  int<lower=2> K;                          // labels
  array[L] int<lower=1> N;                 // hidden states per label, per layer
  int<lower=1> D;                          // input features
  int<lower=1> n_seq;                      // sequences
  array[n_seq] int<lower=1> T;             // frames per sequence
  int<lower=1> F;                          // frames in total (sum(T))
  matrix[F, D] X;                          // frames of all sequences, packed
  array[F] int<lower=1, upper=K> y;        // label of each frame
  array[L] int<lower=1, upper=D> n_inputs; // |C_l|: input columns seen by layer l
  array[sum(n_inputs)] int<lower=1, upper=D> inputs;  // C_1, C_2, ... packed
  int<lower=1, upper=2> partition;         // 1 = full (the paper's), 2 = consistent
  vector<lower=0>[4] sigma2;               // prior variances: emission, bias, transition,
                                           // influence
  int<lower=1> grainsize;                  // (used by fldcrf_reference.stan only)
  vector<lower=0>[n_seq] seq_weight;       // w_n: objective sum_n w_n log P(y_n | x_n)
  int<lower=1> n_threads;                  // threads the likelihood's sums run on
}

transformed data {
  if (sum(T) != F) {
    reject("sum(T) = ", sum(T), " but F = ", F);
  }
  check_prior_variances(sigma2);
  array[L] int S;                          // states per layer
  for (l in 1:L) {
    S[l] = K * N[l];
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
  array[K, prod(N)] int rows_of = label_block_rows(K, N);   // the clamp sets
  array[partition == 1 ? prod(S) : K * prod(N)] int space;
  if (partition == 1) {
    space = linspaced_int_array(prod(S), 1, prod(S));
  } else {
    space = to_array_1d(rows_of);          // row-major: label block after label block
  }
}

parameters {
  vector[n_emission] emission;             // W_l (S_l x |C_l|), column-major, l = 1..L
  vector[sum(S)] bias;                     // b_l
  vector[sum_of_squares(S)] transition;    // A_l (S_l x S_l) [from, to], column-major
  vector[n_influence] influence;           // B_lm (S_l x S_m), pairs l < m in order
}

model {
  // Gaussian prior per parameter group (the objective's penalty, constants dropped)
  target += gaussian_prior_kernel(emission, bias, transition, influence, sigma2);
  // sum_n w_n log P(y_n | x_n)
  target += fldcrf_log_lik(xt1, emission, bias, S, n_inputs, influence_potential(influence, S),
                           transition, T, seq_weight, space, rows_of, y, n_threads);
}

// FLDCRF conditional log-likelihood with its exact analytic gradient, for Stan programs
// compiled with stanc --allow-undefined and this file as the user header (CmdStan's
// USER_HEADER, cmdstanpy's user_header; pystanfldcrf.toolchain passes it with -include).
//
//   fldcrf_log_lik(xt1, emission, bias, S, n_inputs, psi, transition, T, weight, space,
//                  clamp_sets, clamp_of, n_threads)
//     = sum_n weight[n] * (log sum_{h in clamp paths of n} exp(score(h))
//                          - log sum_{h in space^T_n} exp(score(h)))
//
// with score(h) = sum_t node_t(h_t) + sum_{t > 1} sum_l A_l[h_{l,t-1}, h_{l,t}] and
//   node_t(j) = psi[j] + sum_l phi_l[j_l, t],  phi_l = [W_l, b_l] [x_t[C_l]; 1]
// (docs/fldcrf-model.md; j_l: the local state of layer l in joint state j). Joint states
// are numbered 1..prod(S), layer 1 fastest.
//   xt1         [x_t[C_1]; 1; x_t[C_2]; 1; ...] of every frame (columns), all sequences
//               packed: sum(n_inputs) + L rows
//   emission    W_l (S_l x n_inputs[l], column-major), l = 1..L, packed
//   bias        b_l (S_l), l = 1..L, packed
//   psi         prod(S) influence potential of every joint state
//   transition  A_l (S_l x S_l, [from, to], column-major), l = 1..L, packed
//   space       the joint states of the partition space (Z sums over paths in it)
//   clamp_sets  rows: sets of joint states (all of the same size); clamp_of[f] names the
//               set frame f is restricted to in the numerator (its label block / tuple)
//   n_threads   threads that share the sequences (1: this thread only)
//
// One pass per block of sequences computes the state potentials (one Eigen product per
// layer on the block's contiguous frames), the forward-backward sums and the gradient:
// the difference of expected sufficient statistics under the clamped and the free
// distributions (node and transition marginals), with d[W_l, b_l] = d phi_l [x; 1]'.
// The sequences are split into up to 16 blocks of about equal frames (a split that does
// not depend on n_threads); each block's sums and gradient are accumulated on its own,
// the n_threads threads share the blocks, and the blocks are added in order: the result
// is the same, to the last bit, for every number of threads.
//
// Numerics (one scheme, the reference program's): probabilities are scaled per step.
// Forward: u = alpha_{t-1} * exp(r - max r) (r: row maxima of the log transitions),
// normalised to max 1, q = E' u with E = exp(logA - r) (every row of E has maximum 1,
// so max q >= 1); backward the same with column maxima. A step is accepted when every
// sum is above 1e-250, so every term lost to underflow (< 1e-300) is negligible; a
// sequence with any smaller sum is redone exactly in log space. Exact for potentials of
// any magnitude. A chain of one joint state per frame (the numerator of a model with
// one state per label) is a plain sum.
#ifndef PYSTANFLDCRF_FLDCRF_LIKELIHOOD_HPP
#define PYSTANFLDCRF_FLDCRF_LIKELIHOOD_HPP

#ifndef PYSTANFLDCRF_LIKELIHOOD_CORE_ONLY   // (the core alone needs only Eigen)
#include <stan/math.hpp>
#else
#include <Eigen/Dense>
#endif

#include <algorithm>
#include <cmath>
#include <exception>
#include <limits>
#include <ostream>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>

namespace pystanfldcrf {

using Mat = Eigen::MatrixXd;
using Vec = Eigen::VectorXd;

constexpr double kFloor = 1e-250;   // smallest scaled sum accepted on the fast path
constexpr int kBlocks = 16;         // blocks of sequences the sums are split into

/* Log transitions between two lists of joint states and their scaled factors (read-only
   once built; shared by the threads). */
struct Transitions {
  std::vector<int> from, to;      // joint states (0-based) of the two steps
  Mat log_a;                      // log_a(i, j) = sum_l A_l[from_i,l, to_j,l]
  Mat e_row;                      // exp(log_a - r_i): rows with maximum 1
  Mat e_row_t;                    // its transpose (row i contiguous)
  Mat e_col;                      // exp(log_a - c_j): columns with maximum 1
  Vec er, ec;                     // exp(r - max r), exp(c - max c)
  double r_max = 0, c_max = 0;
  int id = 0;                     // index of its accumulators
};

/* What one thread adds up: the log-likelihood and, with gradients, d[W_l, b_l], d psi and
   the pair marginals of every transition object. */
struct Accumulator {
  double total = 0;
  std::vector<Mat> d_wb;          // S_l x (n_inputs[l] + 1)
  Vec d_psi;
  std::vector<Mat> xi_scaled;     // sum of u y' / norm (fast path), times e_row at the end
  std::vector<Mat> xi_direct;     // sum of pair marginals (log-space path and P = 1)
};

/* Local state of every layer in every joint state: digits[j * L + l]. */
inline std::vector<int> joint_digits(const std::vector<int>& S) {
  int J = 1;
  for (int s : S) J *= s;
  const int L = static_cast<int>(S.size());
  std::vector<int> digits(static_cast<size_t>(J) * L);
  for (int j = 0; j < J; ++j) {
    int rest = j;
    for (int l = 0; l < L; ++l) {
      digits[static_cast<size_t>(j) * L + l] = rest % S[l];
      rest /= S[l];
    }
  }
  return digits;
}

class Likelihood {
 public:
  /* wb[l] = [W_l, b_l] (S_l x (n_inputs[l] + 1)). */
  Likelihood(Eigen::Ref<const Mat> xt1, std::vector<Mat> wb, const std::vector<int>& n_inputs,
             const Vec& psi, const Vec& transition, const std::vector<int>& S,
             const std::vector<int>& T, const Vec& weight, const std::vector<int>& space,
             const std::vector<std::vector<int>>& clamp_sets,
             const std::vector<int>& clamp_of)
      : xt1_(xt1), wb_(std::move(wb)), psi_(psi), S_(S), T_(T), weight_(weight),
        L_(static_cast<int>(S.size())) {
    check(L_ >= 1, "S must name at least one layer");
    check(static_cast<int>(n_inputs.size()) == L_, "n_inputs must have one entry per layer");
    check(static_cast<int>(wb_.size()) == L_, "one weight matrix per layer");
    J_ = 1;
    sum_s_ = 0;
    int rows_x = 0;
    for (int l = 0; l < L_; ++l) {
      if (S[l] < 1) throw std::invalid_argument("fldcrf_log_lik: layer sizes must be >= 1");
      check(n_inputs[l] >= 0, "n_inputs must be >= 0");
      check(wb_[l].rows() == S[l] && wb_[l].cols() == n_inputs[l] + 1,
            "emission/bias do not match S and n_inputs");
      offset_.push_back(sum_s_);
      x_offset_.push_back(rows_x);
      J_ *= S[l];
      sum_s_ += S[l];
      rows_x += n_inputs[l] + 1;
    }
    digits_ = joint_digits(S);
    int F = 0;
    for (int t : T) {
      if (t < 1) throw std::invalid_argument("fldcrf_log_lik: sequence lengths must be >= 1");
      start_.push_back(F);
      F += t;
    }
    start_.push_back(F);
    check(xt1_.rows() == rows_x && xt1_.cols() == F,
          "xt1 must be (sum(n_inputs) + L) x sum(T)");
    check(psi.size() == J_, "psi must have prod(S) entries");
    check(weight.size() == static_cast<int>(T.size()), "weight must have one entry per sequence");
    check(static_cast<int>(clamp_of.size()) == F, "clamp_of must have one entry per frame");
    check(!clamp_sets.empty(), "clamp_sets must not be empty");
    int n_trans = 0;
    for (int s : S) n_trans += s * s;
    check(transition.size() == n_trans, "transition must have sum(S^2) entries");
    int pos = 0;
    for (int l = 0; l < L_; ++l) {
      A_.push_back(Eigen::Map<const Mat>(transition.data() + pos, S[l], S[l]));
      pos += S[l] * S[l];
    }
    space_ = to_zero_based(space, "space");
    for (const auto& set : clamp_sets) {
      sets_.push_back(to_zero_based(set, "clamp_sets"));
      check(set.size() == clamp_sets[0].size(), "every clamp set must have the same size");
    }
    for (int c : clamp_of) {
      check(c >= 1 && c <= static_cast<int>(sets_.size()), "clamp_of out of range");
      clamp_of_.push_back(c - 1);
    }
    // node potentials of the partition space: selector * phi + psi
    const int Jz = static_cast<int>(space_.size());
    sel_ = Mat::Zero(Jz, sum_s_);
    psi_z_.resize(Jz);
    for (int i = 0; i < Jz; ++i) {
      for (int l = 0; l < L_; ++l) sel_(i, offset_[l] + digit(space_[i], l)) = 1.0;
      psi_z_(i) = psi_(space_[i]);
    }
    // every transition object the chains use, built once (the threads only read them)
    z_trans_ = add_transitions(space_, space_);
    const size_t n_sets = sets_.size();
    set_trans_.assign(n_sets * n_sets, -1);
    for (size_t n = 0; n < T_.size(); ++n) {
      for (int f = start_[n] + 1; f < start_[n + 1]; ++f) {
        int& idx = set_trans_[clamp_of_[f - 1] * n_sets + clamp_of_[f]];
        if (idx < 0) idx = add_transitions(sets_[clamp_of_[f - 1]], sets_[clamp_of_[f]]);
      }
    }
  }

  /* sum_n w_n log P(y_n | x_n); with gradients, the d_* accessors are filled. */
  double evaluate(bool gradients, int n_threads) {
    grad_ = gradients;
    const int n_seq = static_cast<int>(T_.size());
    // kBlocks blocks of about equal frames whatever n_threads, added in block order: the
    // result does not depend on the number of threads, to the last bit
    const int blocks = std::max(1, std::min(kBlocks, n_seq));
    std::vector<int> bounds(1, 0);   // block b: sequences bounds[b] .. bounds[b + 1] - 1
    const double per_block = static_cast<double>(start_.back()) / blocks;
    for (int b = 1; b < blocks; ++b) {
      int n = bounds.back();
      while (n < n_seq && start_[n + 1] <= b * per_block) ++n;
      bounds.push_back(std::max(n, bounds.back()));
    }
    bounds.push_back(n_seq);
    std::vector<Accumulator> acc(blocks);
    for (auto& a : acc) init(a);
    const int workers = std::max(1, std::min(n_threads, blocks));
    auto work = [this, &bounds, &acc, blocks, workers](int k) {   // blocks k, k + workers, ...
      for (int b = k; b < blocks; b += workers) run(bounds[b], bounds[b + 1], acc[b]);
    };
    if (workers == 1) {
      work(0);
    } else {
      std::vector<std::exception_ptr> errors(workers);
      std::vector<std::thread> threads;
      for (int k = 1; k < workers; ++k) {
        threads.emplace_back([&work, &errors, k]() {
          try {
            work(k);
          } catch (...) {
            errors[k] = std::current_exception();
          }
        });
      }
      try {
        work(0);
      } catch (...) {
        errors[0] = std::current_exception();
      }
      for (auto& t : threads) t.join();
      for (auto& e : errors)
        if (e) std::rethrow_exception(e);
    }
    for (int b = 1; b < blocks; ++b) add(acc[0], acc[b]);
    Accumulator& sum = acc[0];
    if (grad_) {
      d_wb_ = std::move(sum.d_wb);
      d_psi_ = std::move(sum.d_psi);
      d_transition_.clear();
      for (int l = 0; l < L_; ++l) d_transition_.push_back(Mat::Zero(S_[l], S_[l]));
      for (size_t k = 0; k < trans_.size(); ++k) {
        const Transitions& tr = trans_[k];
        Mat g = sum.xi_scaled[k].cwiseProduct(tr.e_row) + sum.xi_direct[k];
        for (size_t i = 0; i < tr.from.size(); ++i) {
          for (size_t j = 0; j < tr.to.size(); ++j) {
            const double v = g(i, j);
            if (v == 0) continue;
            for (int l = 0; l < L_; ++l)
              d_transition_[l](digit(tr.from[i], l), digit(tr.to[j], l)) += v;
          }
        }
      }
    }
    return sum.total;
  }

  const Vec& d_psi() const { return d_psi_; }
  /* d/d emission and d/d bias, packed like the emission and bias vectors. */
  Vec d_emission() const {
    int n = 0;
    for (int l = 0; l < L_; ++l) n += S_[l] * static_cast<int>(d_wb_[l].cols() - 1);
    Vec out(n);
    int pos = 0;
    for (int l = 0; l < L_; ++l) {
      const int c = static_cast<int>(d_wb_[l].cols()) - 1;
      Eigen::Map<Mat>(out.data() + pos, S_[l], c) = d_wb_[l].leftCols(c);
      pos += S_[l] * c;
    }
    return out;
  }
  Vec d_bias() const {
    Vec out(sum_s_);
    for (int l = 0; l < L_; ++l) out.segment(offset_[l], S_[l]) = d_wb_[l].rightCols(1);
    return out;
  }
  /* d/d transition, packed like the transition vector. */
  Vec d_transition() const {
    int n = 0;
    for (int s : S_) n += s * s;
    Vec out(n);
    int pos = 0;
    for (int l = 0; l < L_; ++l) {
      Eigen::Map<Mat>(out.data() + pos, S_[l], S_[l]) = d_transition_[l];
      pos += S_[l] * S_[l];
    }
    return out;
  }

 private:
  static void check(bool ok, const char* what) {
    if (!ok) throw std::invalid_argument(std::string("fldcrf_log_lik: ") + what);
  }

  std::vector<int> to_zero_based(const std::vector<int>& states, const char* name) const {
    std::vector<int> out;
    for (int j : states) {
      if (j < 1 || j > J_)
        throw std::invalid_argument(std::string("fldcrf_log_lik: ") + name
                                    + " has a joint state outside 1..prod(S)");
      out.push_back(j - 1);
    }
    return out;
  }

  int digit(int j, int l) const { return digits_[static_cast<size_t>(j) * L_ + l]; }

  void init(Accumulator& a) const {
    a.total = 0;
    if (!grad_) return;
    for (int l = 0; l < L_; ++l) a.d_wb.push_back(Mat::Zero(wb_[l].rows(), wb_[l].cols()));
    a.d_psi = Vec::Zero(J_);
    for (const auto& tr : trans_) {
      a.xi_scaled.push_back(Mat::Zero(tr.from.size(), tr.to.size()));
      a.xi_direct.push_back(Mat::Zero(tr.from.size(), tr.to.size()));
    }
  }

  static void add(Accumulator& a, const Accumulator& b) {
    a.total += b.total;
    for (size_t l = 0; l < a.d_wb.size(); ++l) a.d_wb[l] += b.d_wb[l];
    if (a.d_psi.size() > 0) a.d_psi += b.d_psi;
    for (size_t k = 0; k < a.xi_scaled.size(); ++k) {
      a.xi_scaled[k] += b.xi_scaled[k];
      a.xi_direct[k] += b.xi_direct[k];
    }
  }

  /* Sequences n0 .. n1 - 1 (frames contiguous): state potentials, chains, gradient. */
  void run(int n0, int n1, Accumulator& acc) const {
    if (n0 >= n1) return;
    const int f0 = start_[n0], nf = start_[n1] - f0;
    Mat phi(sum_s_, nf);
    for (int l = 0; l < L_; ++l)
      phi.middleRows(offset_[l], S_[l]).noalias()
          = wb_[l] * xt1_.block(x_offset_[l], f0, wb_[l].cols(), nf);
    Mat node_z = sel_ * phi;
    node_z.colwise() += psi_z_;
    const int Jz = static_cast<int>(space_.size());
    Mat d_phi = grad_ ? Mat::Zero(sum_s_, nf) : Mat();
    Mat d_node_z = grad_ ? Mat::Zero(Jz, nf) : Mat();
    const int P = static_cast<int>(sets_[0].size());
    const Transitions* z_trans = &trans_[z_trans_];
    const size_t n_sets = sets_.size();
    for (int n = n0; n < n1; ++n) {
      const int T = T_[n];
      const double w = weight_(n);
      if (w == 0) continue;
      const int s = start_[n] - f0;   // first column of the sequence in phi
      // numerator: each frame's clamp set
      Mat node_c(P, T);
      std::vector<const Transitions*> steps(T, nullptr);
      for (int t = 0; t < T; ++t) {
        const int f = start_[n] + t;
        const std::vector<int>& set = sets_[clamp_of_[f]];
        for (int p = 0; p < P; ++p) {
          double v = psi_(set[p]);
          for (int l = 0; l < L_; ++l) v += phi(offset_[l] + digit(set[p], l), s + t);
          node_c(p, t) = v;
        }
        if (t > 0) steps[t] = &trans_[set_trans_[clamp_of_[f - 1] * n_sets + clamp_of_[f]]];
      }
      Mat gamma_c;
      acc.total += w * chain(node_c, steps, w, gamma_c, acc);
      if (grad_) {
        for (int t = 0; t < T; ++t) {
          const std::vector<int>& set = sets_[clamp_of_[start_[n] + t]];
          for (int p = 0; p < P; ++p) {
            const double g = w * gamma_c(p, t);
            acc.d_psi(set[p]) += g;
            for (int l = 0; l < L_; ++l) d_phi(offset_[l] + digit(set[p], l), s + t) += g;
          }
        }
      }
      // partition function over the space
      std::vector<const Transitions*> z_steps(T, z_trans);
      Mat gamma_z;
      acc.total -= w * chain(node_z.middleCols(s, T), z_steps, -w, gamma_z, acc);
      if (grad_) d_node_z.middleCols(s, T) = -w * gamma_z;
    }
    if (!grad_) return;
    d_phi.noalias() += sel_.transpose() * d_node_z;
    Vec rows = d_node_z.rowwise().sum();
    for (int i = 0; i < Jz; ++i) acc.d_psi(space_[i]) += rows(i);
    for (int l = 0; l < L_; ++l)
      acc.d_wb[l].noalias() += d_phi.middleRows(offset_[l], S_[l])
                               * xt1_.block(x_offset_[l], f0, wb_[l].cols(), nf).transpose();
  }

  int add_transitions(const std::vector<int>& from, const std::vector<int>& to) {
    Transitions tr;
    tr.from = from;
    tr.to = to;
    tr.id = static_cast<int>(trans_.size());
    const int a = static_cast<int>(from.size()), b = static_cast<int>(to.size());
    tr.log_a = Mat::Zero(a, b);
    for (int l = 0; l < L_; ++l)
      for (int j = 0; j < b; ++j)
        for (int i = 0; i < a; ++i) tr.log_a(i, j) += A_[l](digit(from[i], l), digit(to[j], l));
    Vec r = tr.log_a.rowwise().maxCoeff();
    Eigen::RowVectorXd c = tr.log_a.colwise().maxCoeff();
    tr.r_max = r.maxCoeff();
    tr.c_max = c.maxCoeff();
    tr.e_row = (tr.log_a.colwise() - r).array().exp().matrix();
    tr.e_col = (tr.log_a.rowwise() - c).array().exp().matrix();
    tr.e_row_t = tr.e_row.transpose();
    tr.er = (r.array() - tr.r_max).exp().matrix();
    tr.ec = (c.transpose().array() - tr.c_max).exp().matrix();
    trans_.push_back(std::move(tr));
    return static_cast<int>(trans_.size()) - 1;
  }

  /* log of the sum over paths of one chain (node: states x T, steps[t]: transitions into
     step t); with gradients, gamma = node marginals and `sign_w` times the pair
     marginals added to the transitions' accumulators in acc. */
  double chain(const Mat& node, const std::vector<const Transitions*>& steps, double sign_w,
               Mat& gamma, Accumulator& acc) const {
    if (node.rows() == 1) return single_chain(node, steps, sign_w, gamma, acc);
    double value;
    if (fast_chain(node, steps, sign_w, gamma, value, acc)) return value;
    return log_chain(node, steps, sign_w, gamma, acc);
  }

  /* One state per frame: one path, its score; every marginal is 1. */
  double single_chain(const Mat& node, const std::vector<const Transitions*>& steps,
                      double sign_w, Mat& gamma, Accumulator& acc) const {
    const int T = static_cast<int>(node.cols());
    double value = node.sum();
    for (int t = 1; t < T; ++t) {
      value += steps[t]->log_a(0, 0);
      if (grad_) acc.xi_direct[steps[t]->id](0, 0) += sign_w;
    }
    if (grad_) gamma = Mat::Ones(1, T);
    return value;
  }

  /* The scaled forward-backward pass (see the numerics above); false when a scaled sum
     falls below the floor (the caller then takes the log-space path). The per-step work
     is plain loops over contiguous columns (axpy form, which the compiler vectorises);
     the log of the scale factors is taken once per 1e100 of their product. */
  bool fast_chain(const Mat& node, const std::vector<const Transitions*>& steps, double sign_w,
                  Mat& gamma, double& value, Accumulator& acc) const {
    const int P = static_cast<int>(node.rows()), T = static_cast<int>(node.cols());
    Eigen::RowVectorXd n_max = node.colwise().maxCoeff();
    Mat en = (node.rowwise() - n_max).array().exp().matrix();
    Mat alpha(P, T);
    Mat u_all(P, grad_ ? T : 1), q_all(P, grad_ ? T : 1);
    alpha.col(0) = en.col(0);
    double log_scale = n_max(0);
    double product = 1;              // scale factors not yet in log_scale
    auto scale_by = [&log_scale, &product](double f) {
      if (product < 1e-100 || product > 1e100) {
        log_scale += std::log(product);
        product = 1;
      }
      product *= f;
    };
    for (int t = 1; t < T; ++t) {
      const Transitions& tr = *steps[t];
      double* u = u_all.col(grad_ ? t : 0).data();
      double* q = q_all.col(grad_ ? t : 0).data();
      const double* a_prev = alpha.col(t - 1).data();
      const double* er = tr.er.data();
      double mu = 0;
      for (int i = 0; i < P; ++i) {
        u[i] = a_prev[i] * er[i];
        mu = std::max(mu, u[i]);
      }
      if (!(mu > 1e-200)) return false;
      const double inv_mu = 1.0 / mu;
      for (int i = 0; i < P; ++i) u[i] *= inv_mu;
      // q = e_row' u: column i of e_row_t is row i of e_row
      std::fill(q, q + P, 0.0);
      const double* et = tr.e_row_t.data();
      for (int i = 0; i < P; ++i) {
        const double ui = u[i];
        const double* col = et + static_cast<size_t>(i) * P;
        for (int j = 0; j < P; ++j) q[j] += ui * col[j];
      }
      double q_min = std::numeric_limits<double>::infinity(), v_max = 0;
      double* a_now = alpha.col(t).data();
      const double* e_now = en.col(t).data();
      for (int j = 0; j < P; ++j) {
        q_min = std::min(q_min, q[j]);
        a_now[j] = q[j] * e_now[j];
        v_max = std::max(v_max, a_now[j]);
      }
      if (!(q_min > kFloor) || !(v_max > 1e-200)) return false;
      const double inv_v = 1.0 / v_max;
      for (int j = 0; j < P; ++j) a_now[j] *= inv_v;
      scale_by(mu);
      scale_by(v_max);
      log_scale += tr.r_max + n_max(t);
    }
    const double last = alpha.col(T - 1).sum();
    value = log_scale + std::log(product) + std::log(last);
    if (!grad_) return true;
    // backward pass, scaled the same way (column maxima)
    Mat beta(P, T);
    beta.col(T - 1).setOnes();
    Mat y_all(P, T);
    Vec yc_buf(P);
    double* yc = yc_buf.data();
    for (int t = T - 1; t >= 1; --t) {
      const Transitions& tr = *steps[t];
      double* y = y_all.col(t).data();
      const double* b_now = beta.col(t).data();
      const double* e_now = en.col(t).data();
      const double* ec = tr.ec.data();
      double m = 0;
      for (int j = 0; j < P; ++j) {
        y[j] = e_now[j] * b_now[j];
        yc[j] = y[j] * ec[j];
        m = std::max(m, yc[j]);
      }
      if (!(m > 1e-200)) return false;
      const double inv_m = 1.0 / m;
      // p = e_col yc, into beta's column t - 1
      double* p = beta.col(t - 1).data();
      std::fill(p, p + P, 0.0);
      const double* ecol = tr.e_col.data();
      for (int j = 0; j < P; ++j) {
        const double w = yc[j] * inv_m;
        const double* col = ecol + static_cast<size_t>(j) * P;
        for (int i = 0; i < P; ++i) p[i] += w * col[i];
      }
      double p_min = std::numeric_limits<double>::infinity(), p_max = 0;
      for (int i = 0; i < P; ++i) {
        p_min = std::min(p_min, p[i]);
        p_max = std::max(p_max, p[i]);
      }
      if (!(p_min > kFloor)) return false;
      const double inv_p = 1.0 / p_max;
      for (int i = 0; i < P; ++i) p[i] *= inv_p;
    }
    gamma = alpha.cwiseProduct(beta);
    Eigen::RowVectorXd norm = gamma.colwise().sum();
    if (!(norm.minCoeff() > kFloor)) return false;
    gamma.array().rowwise() /= norm.array();
    // pair marginals xi_t(i, j) = u_i E_ij y_j / (q . y), grouped by transition object
    Eigen::RowVectorXd qy(T);
    for (int t = 1; t < T; ++t) {
      qy(t) = q_all.col(t).dot(y_all.col(t));
      if (!(qy(t) > kFloor)) return false;
    }
    if (T > 1) {
      bool same = true;
      for (int t = 2; t < T; ++t) same = same && steps[t] == steps[1];
      if (same) {
        Mat ys(P, T - 1);
        for (int t = 1; t < T; ++t) ys.col(t - 1) = y_all.col(t) * (sign_w / qy(t));
        acc.xi_scaled[steps[1]->id].noalias() += u_all.rightCols(T - 1) * ys.transpose();
      } else {
        for (int t = 1; t < T; ++t) {
          const double s = sign_w / qy(t);
          acc.xi_scaled[steps[t]->id].noalias() += (s * u_all.col(t)) * y_all.col(t).transpose();
        }
      }
    }
    return true;
  }

  static double lse(const Vec& v) {
    const double m = v.maxCoeff();
    if (!std::isfinite(m)) return m;
    return m + std::log((v.array() - m).exp().sum());
  }

  /* The same chain exactly in log space (slow; only when the scaled sums underflow). */
  double log_chain(const Mat& node, const std::vector<const Transitions*>& steps,
                   double sign_w, Mat& gamma, Accumulator& acc) const {
    const int P = static_cast<int>(node.rows()), T = static_cast<int>(node.cols());
    Mat la(P, T);
    la.col(0) = node.col(0);
    for (int t = 1; t < T; ++t) {
      const Mat& log_a = steps[t]->log_a;
      for (int j = 0; j < P; ++j) la(j, t) = node(j, t) + lse(la.col(t - 1) + log_a.col(j));
    }
    const double log_z = lse(la.col(T - 1));
    if (!grad_) return log_z;
    Mat lb(P, T);
    lb.col(T - 1).setZero();
    for (int t = T - 1; t >= 1; --t) {
      const Mat& log_a = steps[t]->log_a;
      Vec nb = node.col(t) + lb.col(t);
      for (int i = 0; i < P; ++i) lb(i, t - 1) = lse(log_a.row(i).transpose() + nb);
    }
    gamma = (la + lb).array() - log_z;
    gamma = gamma.array().exp().matrix();
    for (int t = 1; t < T; ++t) {
      const Transitions& tr = *steps[t];
      Mat& xi = acc.xi_direct[tr.id];
      for (int j = 0; j < P; ++j)
        for (int i = 0; i < P; ++i)
          xi(i, j) += sign_w * std::exp(la(i, t - 1) + tr.log_a(i, j) + node(j, t)
                                        + lb(j, t) - log_z);
    }
    return log_z;
  }

  Eigen::Ref<const Mat> xt1_;
  std::vector<Mat> wb_;
  const Vec& psi_;
  std::vector<int> S_;
  std::vector<int> T_;
  const Vec& weight_;
  int L_;
  int J_ = 1, sum_s_ = 0;
  std::vector<int> offset_, x_offset_, start_, digits_, space_, clamp_of_;
  std::vector<std::vector<int>> sets_;
  std::vector<Mat> A_;
  Mat sel_;
  Vec psi_z_;
  std::vector<Transitions> trans_;
  int z_trans_ = 0;
  std::vector<int> set_trans_;    // [a * n_sets + b]: index into trans_
  bool grad_ = false;
  std::vector<Mat> d_wb_;
  Vec d_psi_;
  std::vector<Mat> d_transition_;
};

/* [W_l, b_l] of every layer from the packed emission and bias vectors. */
inline std::vector<Mat> layer_weights(const Vec& emission, const Vec& bias,
                                      const std::vector<int>& S,
                                      const std::vector<int>& n_inputs) {
  if (S.size() != n_inputs.size())
    throw std::invalid_argument("fldcrf_log_lik: n_inputs must have one entry per layer");
  int n_w = 0, n_b = 0;
  for (size_t l = 0; l < S.size(); ++l) {
    n_w += S[l] * n_inputs[l];
    n_b += S[l];
  }
  if (emission.size() != n_w)
    throw std::invalid_argument("fldcrf_log_lik: emission must have sum(S * n_inputs) entries");
  if (bias.size() != n_b)
    throw std::invalid_argument("fldcrf_log_lik: bias must have sum(S) entries");
  std::vector<Mat> wb;
  int pos_w = 0, pos_b = 0;
  for (size_t l = 0; l < S.size(); ++l) {
    Mat m(S[l], n_inputs[l] + 1);
    m.leftCols(n_inputs[l]) = Eigen::Map<const Mat>(emission.data() + pos_w, S[l], n_inputs[l]);
    m.col(n_inputs[l]) = bias.segment(pos_b, S[l]);
    pos_w += S[l] * n_inputs[l];
    pos_b += S[l];
    wb.push_back(std::move(m));
  }
  return wb;
}

}  // namespace pystanfldcrf

#ifndef PYSTANFLDCRF_LIKELIHOOD_CORE_ONLY
/* The Stan function (declared without a body in the programs' functions block). */
template <typename TX, typename TE, typename TB, typename TPsi, typename TA, typename TW>
stan::return_type_t<TE, TB, TPsi, TA> fldcrf_log_lik(
    const TX& xt1, const TE& emission, const TB& bias, const std::vector<int>& S,
    const std::vector<int>& n_inputs, const TPsi& psi, const TA& transition,
    const std::vector<int>& T, const TW& weight, const std::vector<int>& space,
    const std::vector<std::vector<int>>& clamp_sets, const std::vector<int>& clamp_of,
    int n_threads, std::ostream* pstream__) {
  using stan::math::var;
  const auto& x_ref = stan::math::to_ref(xt1);
  const auto& e_ref = stan::math::to_ref(emission);
  const auto& b_ref = stan::math::to_ref(bias);
  const auto& psi_ref = stan::math::to_ref(psi);
  const auto& a_ref = stan::math::to_ref(transition);
  const Eigen::VectorXd e_val = stan::math::value_of(e_ref);
  const Eigen::VectorXd b_val = stan::math::value_of(b_ref);
  const Eigen::VectorXd psi_val = stan::math::value_of(psi_ref);
  const Eigen::VectorXd a_val = stan::math::value_of(a_ref);
  const Eigen::VectorXd w = stan::math::value_of(stan::math::to_ref(weight));
  constexpr bool any_var = stan::is_var<stan::return_type_t<TE, TB, TPsi, TA>>::value;
  pystanfldcrf::Likelihood lik(x_ref, pystanfldcrf::layer_weights(e_val, b_val, S, n_inputs),
                               n_inputs, psi_val, a_val, S, T, w, space, clamp_sets, clamp_of);
  const double value = lik.evaluate(any_var, n_threads);
  if constexpr (!any_var) {
    return value;
  } else {
    using stan::arena_t;
    arena_t<Eigen::VectorXd> d_e = lik.d_emission();
    arena_t<Eigen::VectorXd> d_b = lik.d_bias();
    arena_t<Eigen::VectorXd> d_psi = lik.d_psi();
    arena_t<Eigen::VectorXd> d_a = lik.d_transition();
    arena_t<TE> e_arena = e_ref;
    arena_t<TB> b_arena = b_ref;
    arena_t<TPsi> psi_arena = psi_ref;
    arena_t<TA> a_arena = a_ref;
    var result = value;
    stan::math::reverse_pass_callback(
        [e_arena, b_arena, psi_arena, a_arena, d_e, d_b, d_psi, d_a, result]() mutable {
          const double adj = result.adj();
          if constexpr (stan::is_var<stan::scalar_type_t<TE>>::value)
            e_arena.adj() += adj * d_e;
          if constexpr (stan::is_var<stan::scalar_type_t<TB>>::value)
            b_arena.adj() += adj * d_b;
          if constexpr (stan::is_var<stan::scalar_type_t<TPsi>>::value)
            psi_arena.adj() += adj * d_psi;
          if constexpr (stan::is_var<stan::scalar_type_t<TA>>::value)
            a_arena.adj() += adj * d_a;
        });
    return result;
  }
}

#endif  // PYSTANFLDCRF_LIKELIHOOD_CORE_ONLY
#endif  // PYSTANFLDCRF_FLDCRF_LIKELIHOOD_HPP

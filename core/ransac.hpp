// RANSAC as a template over an estimator (COLMAP-style): the estimator fits
// a model to a sample and scores one correspondence; RANSAC samples, keeps
// the model with the most inliers, adapts its trial count to the inlier
// ratio found so far, and refits on the inliers. An estimator with a quick
// fit gets locally optimised RANSAC (RansacQuickEstimator).
#pragma once

#include <algorithm>
#include <cmath>
#include <concepts>
#include <cstdint>
#include <numeric>
#include <optional>
#include <random>
#include <span>
#include <string>
#include <vector>

namespace scanrig {

template <class E>
concept RansacEstimator = requires(const E& e, std::span<const int> idx, const typename E::Model& m,
                                   int i) {
  typename E::Model;
  { e.size() } -> std::convertible_to<int>;
  { e.min_sample() } -> std::convertible_to<int>;
  { e.fit(idx) } -> std::same_as<std::optional<typename E::Model>>;
  { e.residual(m, i) } -> std::convertible_to<double>;
};

// An estimator that also fits a quick, rougher model to a sample (a linear
// stage without its nonlinear refinement): RANSAC's trials then use the
// quick fit, and only a trial that finds more inliers than any quick fit
// before it is fitted in full, on those inliers (Chum, Matas and Kittler's
// locally optimised RANSAC, 2003).
template <class E>
concept RansacQuickEstimator = RansacEstimator<E> &&
    requires(const E& e, std::span<const int> idx) {
  { e.fit_quick(idx) } -> std::same_as<std::optional<typename E::Model>>;
};

struct RansacOptions {
  double threshold = 15;  // inlier residual; paper section 3.2: 15 pixels
  // 0: the estimator's minimal sample; -k: a k-th of the correspondences
  // (paper section 3.2: -3, a third of the pairs); k > 0: k correspondences.
  int sample_size = 0;
  int min_trials = 5;  // paper: 5 trials (fixed)
  int max_trials = 2000;
  double confidence = 0.999;  // adaptive stop: P(at least one all-inlier sample)
  bool adaptive = true;       // false: exactly min_trials trials, as the paper
  uint32_t seed = 1;
  // With an estimator that has a quick fit (RansacQuickEstimator): trials
  // use it, and the best so far are fitted in full (see there).
  bool local_optimisation = true;
  int local_rounds = 3;  // full fits on the inliers, at most, per better quick fit
};

enum class RansacStop { kConfidence, kMaxTrials, kFixedTrials, kTooFewPoints, kNoModel };

template <class Model>
struct RansacReport {
  std::optional<Model> model;
  std::vector<uint8_t> inliers;  // per correspondence
  int num_inliers = 0;
  int trials = 0;
  RansacStop stop = RansacStop::kNoModel;
  std::string message;
};

template <RansacEstimator E>
RansacReport<typename E::Model> ransac(const E& est, const RansacOptions& opt) {
  using Model = typename E::Model;
  RansacReport<Model> rep;
  const int n = est.size();
  const int requested = opt.sample_size > 0   ? opt.sample_size
                        : opt.sample_size < 0 ? n / -opt.sample_size
                                              : 0;
  const int k = std::max(requested, est.min_sample());
  if (n < k) {
    rep.stop = RansacStop::kTooFewPoints;
    rep.message =
        "need at least " + std::to_string(k) + " correspondences, have " + std::to_string(n);
    return rep;
  }
  std::mt19937 gen(opt.seed);
  std::vector<int> all(n);
  std::iota(all.begin(), all.end(), 0);
  std::vector<uint8_t> mask(n);
  // The correspondences within the threshold of `m` into `in`; their count.
  auto score = [&](const Model& m, std::vector<uint8_t>& in) {
    int count = 0;
    for (int i = 0; i < n; ++i) {
      in[i] = est.residual(m, i) < opt.threshold;
      count += in[i];
    }
    return count;
  };
  auto indices = [&](const std::vector<uint8_t>& in) {
    std::vector<int> out;
    for (int i = 0; i < n; ++i)
      if (in[i]) out.push_back(i);
    return out;
  };
  int needed = opt.adaptive ? opt.max_trials : opt.min_trials;
  int best_quick = 0;
  for (rep.trials = 0; rep.trials < needed; ++rep.trials) {
    // Partial Fisher-Yates: the first k entries become the sample.
    for (int i = 0; i < k; ++i)
      std::swap(all[i], all[i + std::uniform_int_distribution<int>(0, n - 1 - i)(gen)]);
    const std::span<const int> sample(all.data(), k);
    std::optional<Model> m;
    if constexpr (RansacQuickEstimator<E>) {
      m = opt.local_optimisation ? est.fit_quick(sample) : est.fit(sample);
    } else {
      m = est.fit(sample);
    }
    if (!m) continue;
    int count = score(*m, mask);
    if constexpr (RansacQuickEstimator<E>) {
      if (opt.local_optimisation && count > best_quick) {
        best_quick = count;
        // The full fit on the quick model's inliers (or its sample), again
        // on the full fit's while they grow.
        for (int round = 0; round < opt.local_rounds; ++round) {
          std::vector<int> in = indices(mask);
          if (static_cast<int>(in.size()) < k) in.assign(sample.begin(), sample.end());
          const auto full = est.fit(in);
          if (!full) break;
          std::vector<uint8_t> m2(n);
          const int c2 = score(*full, m2);
          if (c2 < count || (round > 0 && c2 == count)) break;
          m = full;
          count = c2;
          mask = std::move(m2);
        }
      }
    }
    if (count > rep.num_inliers) {
      rep.num_inliers = count;
      rep.model = m;
      rep.inliers = mask;
      if (opt.adaptive) {
        const double w = double(count) / n;
        const double p_good = std::pow(w, est.min_sample());
        const int t = p_good >= 1
                          ? opt.min_trials
                          : static_cast<int>(std::ceil(std::log(1 - opt.confidence) /
                                                       std::log(std::max(1e-12, 1 - p_good))));
        needed = std::clamp(t, opt.min_trials, opt.max_trials);
      }
    }
  }
  if (!rep.model) {
    rep.stop = RansacStop::kNoModel;
    rep.message = "no sample gave a model in " + std::to_string(rep.trials) + " trials";
    return rep;
  }
  // Refit on all inliers, then take the refit's inliers if it is no worse.
  const std::vector<int> in = indices(rep.inliers);
  if (static_cast<int>(in.size()) >= est.min_sample()) {
    if (auto refit = est.fit(in)) {
      const int count = score(*refit, mask);
      if (count >= rep.num_inliers) {
        rep.model = refit;
        rep.inliers = mask;
        rep.num_inliers = count;
      }
    }
  }
  rep.stop = !opt.adaptive                  ? RansacStop::kFixedTrials
             : rep.trials >= opt.max_trials ? RansacStop::kMaxTrials
                                            : RansacStop::kConfidence;
  rep.message = std::to_string(rep.num_inliers) + " of " + std::to_string(n) + " inliers after " +
                std::to_string(rep.trials) + " trials";
  return rep;
}

}  // namespace scanrig

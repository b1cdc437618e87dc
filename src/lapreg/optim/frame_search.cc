#include "lapreg/optim/frame_search.h"

#include <algorithm>
#include <numeric>
#include <optional>
#include <random>
#include <stdexcept>

#include "lapreg/optim/cmaes_registration.h"
#include "lapreg/util/errors.h"
#include "lapreg/util/seeding.h"

namespace lapreg {
namespace {

struct Candidate {
  Mat4 pose;
  double cost;
  std::string origin;
};

// Indices of `count` poses drawn without replacement from [0, n), all when n <= count.
std::vector<size_t> Sample(size_t n, size_t count, uint64_t seed) {
  std::vector<size_t> idx(n);
  std::iota(idx.begin(), idx.end(), size_t(0));
  if (n <= count) return idx;
  std::mt19937_64 rng(seed);
  for (size_t i = 0; i < count; ++i) {
    std::uniform_int_distribution<size_t> pick(i, n - 1);
    std::swap(idx[i], idx[pick(rng)]);
  }
  idx.resize(count);
  return idx;
}

bool Apart(const Mat4& a, const std::vector<Candidate>& kept, const Patient& patient,
           double apart_m) {
  for (const Candidate& k : kept)
    if (PoseError(RelativePose(k.pose, a), patient.liver_moments) <= apart_m) return false;
  return true;
}

}  // namespace

ObservationSettings SearchSettings(int height, int width) {
  ObservationSettings s;
  s.raster.width = width;
  s.raster.height = height;
  s.band_radius = 1;
  return s;
}

Renderer SearchRenderer(const Patient& patient, int width) {
  return Renderer(patient, SearchSettings(AspectHeight(patient.intrinsics, width), width));
}

TargetAtWidth RenderedTarget(const Patient& patient, const Mat4& cam_from_model) {
  return [&patient, cam_from_model](int width) {
    const Renderer renderer = SearchRenderer(patient, width);
    RealTarget t;
    t.height = renderer.height();
    t.width = renderer.width();
    t.obs.resize(size_t(kNumChannels) * t.height * t.width);
    renderer.Observe({cam_from_model}, t.obs.data());
    return t;
  };
}

void FrameSearchConfig::Validate() const {
  if (screen < 0) FailInput("--search-screen", "must be >= 0");
  if (keep < 0) FailInput("--search-keep", "must be >= 0");
  if (coarse_width < 8 || coarse_width > 4096)
    FailInput("--search-coarse-width", "must lie in 8..4096");
  if (fine_width < 8 || fine_width > 4096) FailInput("--search-fine-width", "must lie in 8..4096");
  if (coarse_renders < 1) FailInput("--search-coarse-renders", "must be >= 1");
  if (restart_renders < 1) FailInput("--search-restart-renders", "must be >= 1");
  if (fine_renders < 1) FailInput("--search-fine-renders", "must be >= 1");
  if (restarts < 0 || restarts > 8) FailInput("--search-restarts", "must lie in 0..8");
  if (fine_starts < 1) FailInput("--search-fine-starts", "must be >= 1");
  if (!(coarse_truncation > 0 && coarse_truncation <= 1))
    FailInput("--search-coarse-truncation", "must lie in (0, 1]");
  if (!(fine_truncation > 0 && fine_truncation <= 1))
    FailInput("--search-fine-truncation", "must lie in (0, 1]");
  if (!(sigma_mm > 0) || !(sigma_deg > 0) || !(fine_scale > 0))
    throw std::invalid_argument("FrameSearchConfig: step sizes must be > 0");
  alignment.Validate();
}

std::vector<Alignment> AlignPoses(const Renderer& renderer, const std::vector<Mat4>& cam_from_model,
                                  const RealTarget& target, const AlignmentSettings& settings) {
  if (target.height != renderer.height() || target.width != renderer.width())
    throw std::invalid_argument("AlignPoses: the target's size is not the renderer's");
  const size_t size = size_t(kNumChannels) * renderer.height() * renderer.width();
  std::vector<float> obs(cam_from_model.size() * size);
  renderer.Observe(cam_from_model, obs.data(),
                   target.visibility.empty() ? nullptr : target.visibility.data());
  const AlignmentTarget aligned(target.obs.data(), renderer.height(), renderer.width(), settings);
  std::vector<Alignment> out;
  for (size_t k = 0; k < cam_from_model.size(); ++k) out.push_back(aligned.Compare(&obs[k * size]));
  return out;
}

SearchRenderers::SearchRenderers(const Patient& patient, const FrameSearchConfig& config)
    : coarse(SearchRenderer(patient, config.coarse_width)),
      fine(SearchRenderer(patient, config.fine_width)) {}

FrameSearchResult SearchFrame(const Patient& patient, const std::vector<Mat4>& starts,
                              const std::vector<Mat4>& bank, const TargetAtWidth& target_at,
                              const FrameSearchConfig& config, const SearchRenderers* renderers) {
  config.Validate();
  std::optional<SearchRenderers> own;
  if (!renderers) renderers = &own.emplace(patient, config);
  if (renderers->coarse.width() != config.coarse_width ||
      renderers->fine.width() != config.fine_width)
    throw std::invalid_argument("SearchFrame: the renderers are not of the config's sizes");
  if (starts.empty() && (bank.empty() || config.screen == 0 || config.keep == 0))
    throw std::invalid_argument("SearchFrame: no start and no pose-bank pose to screen");
  const Vec3& pivot = patient.liver_moments.mean;
  FrameSearchResult out;

  // 1. Screening, at the coarse size.
  const Renderer& coarse = renderers->coarse;
  const RealTarget coarse_target = target_at(config.coarse_width);
  if (coarse_target.height != coarse.height() || coarse_target.width != coarse.width())
    throw std::invalid_argument("SearchFrame: the target's size is not the coarse renders'");
  CmaesRegistrationConfig cc;
  cc.alignment = config.alignment;
  cc.alignment.truncation = config.coarse_truncation;
  std::vector<Candidate> begin;
  for (size_t k = 0; k < starts.size(); ++k)
    begin.push_back({starts[k], NAN, "start " + std::to_string(k)});
  if (!bank.empty() && config.screen > 0 && config.keep > 0) {
    const std::vector<size_t> drawn =
        Sample(bank.size(), size_t(config.screen), StreamSeed(config.seed, 0x5c2eull));
    std::vector<Mat4> screened;
    for (size_t i : drawn) screened.push_back(bank[i]);
    const std::vector<size_t> ranked =
        RankAligned(coarse, screened, coarse_target.obs, coarse_target.visibility, cc.alignment,
                    screened.size());
    out.renders += int(screened.size());
    std::vector<Candidate> kept;
    for (size_t r = 0; r < ranked.size() && int(kept.size()) < config.keep; ++r)
      if (Apart(screened[ranked[r]], kept, patient, config.apart_m))
        kept.push_back({screened[ranked[r]], NAN, "bank " + std::to_string(drawn[ranked[r]])});
    begin.insert(begin.end(), kept.begin(), kept.end());
  }

  // 2. Coarse CMA-ES from every start, 3. IPOP restarts from the best.
  cc.sigma_mm = config.sigma_mm;
  cc.sigma_deg = config.sigma_deg;
  cc.max_renders = config.coarse_renders;
  std::vector<Candidate> coarse_results;
  auto run = [&](const Renderer& renderer, const RealTarget& target, const Candidate& from,
                 const CmaesRegistrationConfig& c, const std::string& origin) {
    const CmaesRegistration r =
        RegisterCmaes(renderer, pivot, from.pose, target.obs, target.visibility, c);
    out.renders += r.renders;
    return Candidate{r.cam_from_model, r.cost, origin};
  };
  for (size_t k = 0; k < begin.size(); ++k) {
    cc.seed = StreamSeed(config.seed, 0x100 + k);
    coarse_results.push_back(run(coarse, coarse_target, begin[k], cc, begin[k].origin));
  }
  auto by_cost = [](const Candidate& a, const Candidate& b) { return a.cost < b.cost; };
  for (int r = 1; r <= config.restarts; ++r) {
    const Candidate best = *std::min_element(coarse_results.begin(), coarse_results.end(), by_cost);
    CmaesRegistrationConfig rc = cc;
    rc.population = 9 << r;  // CMA-ES's default for six dimensions, doubled each restart
    rc.max_renders = config.restart_renders << (r - 1);
    rc.seed = StreamSeed(config.seed, 0x200 + r);
    coarse_results.push_back(
        run(coarse, coarse_target, best, rc, best.origin + ", restart " + std::to_string(r)));
  }

  // 4. Fine refinement of the best coarse results that lie apart.
  std::stable_sort(coarse_results.begin(), coarse_results.end(), by_cost);
  std::vector<Candidate> chosen;
  for (const Candidate& c : coarse_results)
    if (int(chosen.size()) < config.fine_starts && Apart(c.pose, chosen, patient, config.apart_m))
      chosen.push_back(c);
  const Renderer& fine = renderers->fine;
  const RealTarget fine_target = target_at(config.fine_width);
  if (fine_target.height != fine.height() || fine_target.width != fine.width())
    throw std::invalid_argument("SearchFrame: the target's size is not the fine renders'");
  CmaesRegistrationConfig fc = cc;
  fc.alignment.truncation = config.fine_truncation;
  fc.sigma_mm = config.sigma_mm * config.fine_scale;
  fc.sigma_deg = config.sigma_deg * config.fine_scale;
  fc.max_renders = config.fine_renders;
  std::optional<Candidate> winner;
  for (size_t k = 0; k < chosen.size(); ++k) {
    fc.seed = StreamSeed(config.seed, 0x300 + k);
    const Candidate c = run(fine, fine_target, chosen[k], fc, chosen[k].origin);
    if (!winner || c.cost < winner->cost) winner = c;
  }
  out.cam_from_model = winner->pose;
  out.origin = winner->origin;
  out.alignment = AlignPoses(fine, {winner->pose}, fine_target, fc.alignment)[0];
  ++out.renders;
  return out;
}

}  // namespace lapreg

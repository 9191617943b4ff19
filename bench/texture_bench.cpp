// Texture map quality and cost against ground truth: simulated stations
// textured with their true cameras and with the cameras the registration
// finds, in every blending mode with and without photometric compensation.
// Colour error against truth/texture.png (mean absolute error per channel
// over covered cells, in a band around seams and away from them), coverage,
// occluded cells that took colour anyway, times and peak memory at the
// paper's resolution next to its Table 1. Prints tables, writes JSON.
// Usage: texture_bench [--stations N] [--first-station K] [--photos K]
//                      [--cameras truth,registered] [--zbuffer on|off] [--json FILE]
// TEXTURE_BENCH_DEBUG=1 lists the occluded cells that took colour;
// TEXTURE_BENCH_PNG=PREFIX writes PREFIX<layer>.png per photo of the last
// station: green seen, blue hidden and hidden, red hidden but in view.
#include <fcntl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "core/camera_io.hpp"
#include "core/texture.hpp"
#include "simulators/station.hpp"
#include "simulators/worlds.hpp"
#include "tools/register.hpp"

namespace {

using namespace scanrig;
using Clock = std::chrono::steady_clock;

double since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double pct(std::vector<double> v, double q) {
  std::erase_if(v, [](double x) { return std::isnan(x); });
  if (v.empty()) return NAN;
  std::sort(v.begin(), v.end());
  return v[std::min(v.size() - 1, static_cast<size_t>(q * (v.size() - 1) + 0.5))];
}

struct Config {
  BlendMode mode;
  bool compensate;
  std::string name() const {
    return std::string(blend_mode_name(mode)) + (compensate ? "+comp" : "");
  }
};

struct Score {
  double mae = 0, seam = 0, away = 0, coverage = 0, blend_s = 0;
  int seam_cells = 0;
};

// Mean absolute error per channel (mean of the three) over covered cells
// with a true colour, split by the seam band.
Score score(const Scan& scan, const cv::Mat& truth, const TextureResult& r) {
  const cv::Mat_<uint8_t> band = seam_band(r, 3);
  double all = 0, seam = 0, away = 0;
  long n = 0, ns = 0, na = 0, valid = 0;
  for (int y = 0; y < scan.rows; ++y)
    for (int x = 0; x < scan.cols; ++x) {
      if (!scan.valid(y, x)) continue;
      ++valid;
      if (!r.covered(y, x)) continue;
      const cv::Vec3b a = r.texture(y, x), b = truth.at<cv::Vec3b>(y, x);
      const double e =
          (std::abs(a[0] - b[0]) + std::abs(a[1] - b[1]) + std::abs(a[2] - b[2])) / 3.0;
      all += e;
      ++n;
      if (band(y, x)) {
        seam += e;
        ++ns;
      } else {
        away += e;
        ++na;
      }
    }
  Score s;
  s.mae = n ? all / n : NAN;
  s.seam = ns ? seam / ns : NAN;
  s.away = na ? away / na : NAN;
  s.seam_cells = static_cast<int>(ns);
  s.coverage = valid ? double(n) / valid : 0;
  s.blend_s = r.times.compensation_s + r.times.blending_s;
  return s;
}

// Seen cells that the true camera cannot see: colour taken from an
// occluder. The surface point is the one the scanner's beam really hit
// (the scan's point carries range noise, which no Z-buffer can know). It is
// occluded when the camera's ray to it meets something more than 15 cm
// nearer. `violations` counts those whose occlusion holds for the rays one
// photo pixel to either side as well: the photo's pixel, and the sampling
// kernel of a cell, straddle an occluder's edge that passes closer than
// that, so its colour there is a mix whichever way the cell is decided.
// `strict_violations` counts every seen cell whose centre ray to the scan's
// (noisy) point is blocked; `violations` is the part of those.
// And the other way: cells declared hidden that the true camera sees
// (nothing nearer by more than 5 cm), colour lost to a too careful
// Z-buffer.
struct Visibility {
  int violations = 0;         // seen, and occluded beyond a pixel's doubt
  int strict_violations = 0;  // seen, and the centre ray to the scan's point occluded
  int false_hidden = 0;       // hidden but in view
  int hidden = 0;             // all hidden cells with a return, inside the photo
};

Visibility check_visibility(const sim::Scene& scene, const Scan& scan, const TextureBuilder& b,
                            const std::vector<OpenCvCamera>& truth_of_layer) {
  Visibility v;
  const auto& layers = b.layers();
  const bool debug = std::getenv("TEXTURE_BENCH_DEBUG") != nullptr;
  for (size_t i = 0; i < layers.size(); ++i) {
    const PhotoLayer& l = layers[i];
    const OpenCvCamera& cam = truth_of_layer[i];
    const Eigen::Vector3f centre = cam.centre_laser().cast<float>();
    const Eigen::Matrix3f laser_from_camera = cam.R.transpose().cast<float>();
    // Is the camera's ray through pixel px blocked more than 15 cm before depth d?
    auto blocked = [&](const Eigen::Vector2d& px, float d) {
      const Eigen::Vector2d xn = cam.undistort_pixel(px);
      const Eigen::Vector3f dir =
          (laser_from_camera * Eigen::Vector3f(xn.x(), xn.y(), 1)).normalized();
      const auto hit = scene.intersect(centre, dir);
      return hit && hit->t < d - 0.15f;
    };
    cv::Mat3b dbg;
    if (std::getenv("TEXTURE_BENCH_PNG"))
      dbg = cv::Mat3b(l.box.height, l.box.width, cv::Vec3b(0, 0, 0));
    for (int y = 0; y < l.box.height; ++y)
      for (int x = 0; x < l.box.width; ++x) {
        const int r = l.box.y + y, c = l.box.x + x;
        const bool seen = l.seen(y, x);
        if (!seen && !(l.inside(y, x) && scan.valid(r, c))) continue;
        const cv::Vec3f p = scan.xyz_m(r, c);
        const Eigen::Vector3f X(p[0], p[1], p[2]);
        const float d = (X - centre).norm();
        const auto hit = scene.intersect(centre, (X - centre) / d);
        if (!seen) {
          ++v.hidden;
          v.false_hidden += !hit || hit->t >= d - 0.05f;
          if (!dbg.empty())
            dbg(y, x) = (!hit || hit->t >= d - 0.05f) ? cv::Vec3b(0, 0, 255) : cv::Vec3b(255, 0, 0);
          continue;
        }
        if (!dbg.empty()) dbg(y, x) = cv::Vec3b(0, 160, 0);
        if (!hit || hit->t >= d - 0.15f) continue;
        ++v.strict_violations;
        const auto beam = scene.intersect(Eigen::Vector3f::Zero(), X.normalized());
        const Eigen::Vector3f P = beam ? Eigen::Vector3f(beam->p) : X;
        const auto px = cam.project(P.cast<double>());
        if (!px) continue;
        const float dp = (P - centre).norm();
        bool all = true;
        for (const Eigen::Vector2d& off :
             {Eigen::Vector2d(0, 0), Eigen::Vector2d(1, 0), Eigen::Vector2d(-1, 0),
              Eigen::Vector2d(0, 1), Eigen::Vector2d(0, -1)})
          all = all && blocked(*px + off, dp);
        v.violations += all;
        if (debug)
          std::fprintf(stderr, "occluded layer %zu cell %d,%d range %.2f hidden by %.2f m%s\n", i,
                       r, c, scan.range_m(r, c), d - hit->t,
                       all ? "" : " (within a pixel of the occluder's edge)");
        if (debug) {
          const Eigen::Vector3f q(hit->p);
          const auto sh = scene.intersect(Eigen::Vector3f::Zero(), q.normalized());
          std::fprintf(stderr, "  camera %.3f %.3f %.3f occluder pattern %d cos %.3f\n", centre.x(),
                       centre.y(), centre.z(), int(scene.materials[hit->material].pattern),
                       std::abs(hit->n.normalized().dot(Eigen::Vector3f(hit->p).normalized())));
          for (int dr = -4; dr <= 4; ++dr) {
            for (int dc = -4; dc <= 4; ++dc)
              std::fprintf(stderr, " %6.2f",
                           scan.valid(r + dr, c + dc) ? scan.range_m(r + dr, c + dc) : 0.f);
            std::fprintf(stderr, "\n");
          }
          {
            const Eigen::Vector3f qd = Eigen::Vector3f(hit->p).normalized();
            int br = r, bc = c;
            float best = 1e9f;
            for (int rr = std::max(0, r - 30); rr < std::min(scan.rows, r + 30); ++rr)
              for (int cc = std::max(0, c - 30); cc < std::min(scan.cols, c + 30); ++cc) {
                const float az = scan.azimuth_rad(rr, cc), el = scan.elevation_rad(rr, cc);
                const Eigen::Vector3f dd(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az),
                                         std::sin(el));
                const float e = (dd - qd).norm();
                if (e < best) {
                  best = e;
                  br = rr;
                  bc = cc;
                }
              }
            std::fprintf(stderr, "  occluder's cell %d,%d:\n", br, bc);
            static const Scan filled = fill_occluder_gaps(scan, 3);
            for (int dr = -6; dr <= 6; ++dr) {
              for (int dc = -4; dc <= 4; ++dc)
                std::fprintf(
                    stderr, " %6.2f",
                    filled.valid(br + dr, bc + dc) ? filled.range_m(br + dr, bc + dc) : 0.f);
              std::fprintf(stderr, "\n");
            }
            std::fprintf(stderr, "  original:\n");
            for (int dr = -6; dr <= 6; ++dr) {
              for (int dc = -4; dc <= 4; ++dc)
                std::fprintf(stderr, " %6.2f",
                             scan.valid(br + dr, bc + dc) ? scan.range_m(br + dr, bc + dc) : 0.f);
              std::fprintf(stderr, "\n");
            }
          }
          std::fprintf(stderr,
                       "  occluder prim %d material %d at %.2f %.2f %.2f (range %.2f); scanner's "
                       "ray there hits prim %d at %.2f\n",
                       hit->prim, hit->material, q.x(), q.y(), q.z(), q.norm(), sh ? sh->prim : -1,
                       sh ? sh->t : -1.f);
        }
      }
    if (!dbg.empty())
      cv::imwrite(std::string(std::getenv("TEXTURE_BENCH_PNG")) + std::to_string(i) + ".png", dbg);
  }
  return v;
}

}  // namespace

int main(int argc, char** argv) {
  int stations = 4, photos = 12, first_station = 0;
  bool without_zbuffer = false;
  std::string cameras_arg = "truth,registered", json_path = "bench-texture.json";
  for (int i = 1; i + 1 < argc; i += 2) {
    if (!std::strcmp(argv[i], "--stations"))
      stations = std::max(1, std::atoi(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--zbuffer"))
      without_zbuffer = !std::strcmp(argv[i + 1], "off");
    else if (!std::strcmp(argv[i], "--first-station"))
      first_station = std::max(0, std::atoi(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--photos"))
      photos = std::max(1, std::atoi(argv[i + 1]));
    else if (!std::strcmp(argv[i], "--cameras"))
      cameras_arg = argv[i + 1];
    else if (!std::strcmp(argv[i], "--json"))
      json_path = argv[i + 1];
  }
  std::vector<std::string> sources;
  {
    std::stringstream ss(cameras_arg);
    for (std::string m; std::getline(ss, m, ',');) sources.push_back(m);
  }
  std::vector<Config> configs;
  for (BlendMode m :
       {BlendMode::kAverage, BlendMode::kRectangular, BlendMode::kWeighted, BlendMode::kMultiband})
    for (bool comp : {false, true}) configs.push_back({m, comp});

  std::map<std::string, std::vector<Score>> scores;  // "source/config"
  std::map<std::string, std::vector<double>> zbuf_s, reproj_s, grid_s, fill_s;
  std::map<std::string, int> violations, strict_violations, false_hidden, hidden_cells, layers_used,
      photos_total;
  nlohmann::json per_station = nlohmann::json::array();
  nlohmann::json memory = nlohmann::json::array();
  for (int k = first_station; k < first_station + stations; ++k) {
    sim::StationOptions so;
    so.seed = 2000 + k;
    so.photos = photos;
    so.scene = k % 4 >= 2 ? sim::SceneKind::kFarmhouse : sim::SceneKind::kLaboratory;
    so.mount = k % 2 == 1 ? sim::MountKind::kPortrait : sim::MountKind::kLandscape;
    const sim::Station st = sim::simulate_station(so);
    const sim::Scene scene = sim::make_world(so.scene, so.seed);
    for (const std::string& src : sources) {
      TextureOptions opt;
      // --zbuffer off: every cell in a photo's frame takes its colour (the
      // paper's Fig. 6a), to show what the occlusion counts catch.
      if (without_zbuffer) opt.occlusion_tolerance_m = 1e9;
      TextureBuilder builder(st.scan, opt);
      std::vector<OpenCvCamera> truth_of_layer;
      for (int p = 0; p < photos; ++p) {
        const sim::Shot& shot = st.shots[p];
        OpenCvCamera cam = shot.truth;
        if (src == "registered") {
          Photo ph;
          ph.bgr = shot.image;
          ph.pan_deg = shot.pan_deg;
          RegisterInputs in;
          in.rig = st.nominal;
          auto rep = register_with_rig(st.scan, ph, in);
          if (!rep || !rep->success || !rep->exported) {
            builder.skip(std::to_string(p), "registration failed");
            continue;
          }
          cam = rep->exported->camera;
        }
        const size_t before = builder.layers().size();
        if (auto r = builder.add_photo(std::to_string(p), shot.image, cam); !r) {
          std::fprintf(stderr, "%s\n", r.error().message.c_str());
          continue;
        }
        if (builder.layers().size() > before) truth_of_layer.push_back(shot.truth);
      }
      const Visibility vis = check_visibility(scene, st.scan, builder, truth_of_layer);
      const int viol = vis.violations;
      violations[src] += viol;
      strict_violations[src] += vis.strict_violations;
      false_hidden[src] += vis.false_hidden;
      hidden_cells[src] += vis.hidden;
      layers_used[src] += static_cast<int>(builder.layers().size());
      photos_total[src] += photos;
      nlohmann::json js = {{"station", so.seed},
                           {"cameras", src},
                           {"photos_used", builder.layers().size()},
                           {"occlusion_violations", viol},
                           {"strict_occlusion_violations", vis.strict_violations},
                           {"false_hidden", vis.false_hidden},
                           {"hidden", vis.hidden}};
      for (const Config& c : configs) {
        TextureOptions o = opt;
        o.blend = c.mode;
        o.compensate_exposure = o.compensate_vignetting = c.compensate;
        const TextureResult r =
            compose_texture(builder.grid(), builder.layers(), builder.reports(), o);
        const Score s = score(st.scan, st.truth_texture, r);
        scores[src + "/" + c.name()].push_back(s);
        js[c.name()] = {{"mae", s.mae},
                        {"seam_mae", s.seam},
                        {"away_mae", s.away},
                        {"coverage", s.coverage},
                        {"blend_s", s.blend_s}};
        std::fprintf(
            stderr, "station %d %-10s %-17s mae %5.2f seam %5.2f away %5.2f cover %.2f %.3f s\n",
            so.seed, src.c_str(), c.name().c_str(), s.mae, s.seam, s.away, s.coverage, s.blend_s);
      }
      per_station.push_back(js);
      if (src == "truth") {
        // Re-projection cost per photo, from the builder's totals.
        const TextureResult all = compose_texture(builder.grid(), {}, {}, opt, builder.times());
        zbuf_s[src].push_back(all.times.zbuffer_s / photos);
        reproj_s[src].push_back(all.times.reprojection_s / photos);
        grid_s[src].push_back(all.times.grid_s);
        const auto t0 = std::chrono::steady_clock::now();
        const Scan filled = fill_occluder_gaps(st.scan, opt.occluder_fill_cells);
        fill_s[src].push_back(
            std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
      }
      if (k == 0 && src == "truth") {
        // Peak memory and time of `scanrig texture` on this station with its
        // true cameras, per mode: the whole command as a user runs it
        // (reading the scan, one photo at a time, blending, all the files).
        const std::string dir = "/tmp/scanrig_texture_bench";
        std::filesystem::remove_all(dir);
        if (!sim::write_station(st, dir + "/st")) break;
        std::vector<std::string> args = {SCANRIG_BIN, "texture", dir + "/st/scan.ptx"};
        for (int p = 0; p < photos; ++p) {
          CameraFile f;
          f.camera = st.shots[p].truth;
          const std::string yml = dir + "/c" + std::to_string(p) + ".yml";
          (void)write_camera_yml(yml, f);
          args.push_back("--camera");
          args.push_back(yml);
        }
        for (int p = 0; p < photos; ++p) {
          char name[32];
          std::snprintf(name, sizeof name, "/st/photos/%02d.png", p);
          args.push_back(dir + name);
        }
        // Each mode at the scan's resolution, then the default (multiband)
        // zoomed to the photos' resolution (paper 4.1, last paragraph).
        struct Run {
          BlendMode mode;
          int zoom;
        };
        for (const Run run : {Run{BlendMode::kAverage, 1}, Run{BlendMode::kRectangular, 1},
                              Run{BlendMode::kWeighted, 1}, Run{BlendMode::kMultiband, 1},
                              Run{BlendMode::kMultiband, 2}, Run{BlendMode::kMultiband, 4}}) {
          const BlendMode m = run.mode;
          std::vector<std::string> a = args;
          for (std::string x :
               {std::string("--blend"), std::string(blend_mode_name(m)), std::string("--zoom"),
                std::to_string(run.zoom), std::string("-o"), dir + "/out"})
            a.push_back(x);
          const auto t0 = Clock::now();
          const pid_t pid = fork();
          if (pid == 0) {
            std::vector<char*> argv2;
            for (std::string& x : a) argv2.push_back(x.data());
            argv2.push_back(nullptr);
            const int null = open("/dev/null", O_WRONLY);
            dup2(null, 1);
            execv(argv2[0], argv2.data());
            _exit(127);
          }
          int status = 0;
          rusage ru{};
          wait4(pid, &status, 0, &ru);
          const double wall = since(t0);
          double blend_s = NAN;
          std::ifstream rep(dir + "/out/texture_report.json");
          if (rep) {
            const auto j = nlohmann::json::parse(rep, nullptr, false);
            if (!j.is_discarded())
              blend_s = j["times_s"]["compensation"].get<double>() +
                        j["times_s"]["blending"].get<double>();
          }
          memory.push_back({{"mode", blend_mode_name(m)},
                            {"zoom", run.zoom},
                            {"exit", WIFEXITED(status) ? WEXITSTATUS(status) : -1},
                            {"peak_rss_mib", ru.ru_maxrss / 1024.0},
                            {"total_s", wall},
                            {"blend_s", blend_s}});
        }
        std::filesystem::remove_all(dir);
      }
    }
  }

  std::printf(
      "\nTexture against truth/texture.png: %d stations x %d photos (1850 x 444 scan, "
      "1536 x 1024 photos)\n",
      stations, photos);
  std::printf(
      "mean absolute error per channel (8-bit), over covered cells; seam band = 3 cells "
      "around where a photo's area ends inside another's\n\n");
  std::printf("%-10s %-18s %8s %9s %9s %10s %9s %9s\n", "cameras", "blending", "MAE", "seam MAE",
              "away MAE", "seam/away", "coverage", "blend s");
  nlohmann::json summary = nlohmann::json::object();
  for (const std::string& src : sources)
    for (const Config& c : configs) {
      const auto& v = scores[src + "/" + c.name()];
      std::vector<double> mae, seam, away, cov, t;
      for (const Score& s : v) {
        mae.push_back(s.mae);
        seam.push_back(s.seam);
        away.push_back(s.away);
        cov.push_back(s.coverage);
        t.push_back(s.blend_s);
      }
      const double m = pct(mae, 0.5), sm = pct(seam, 0.5), aw = pct(away, 0.5);
      std::printf("%-10s %-18s %8.2f %9.2f %9.2f %10.2f %8.1f%% %9.3f\n", src.c_str(),
                  c.name().c_str(), m, sm, aw, sm / aw, 100 * pct(cov, 0.5), pct(t, 0.5));
      summary[src][c.name()] = {{"median_mae", m},
                                {"median_seam_mae", sm},
                                {"median_away_mae", aw},
                                {"seam_over_away", sm / aw},
                                {"median_coverage", pct(cov, 0.5)},
                                {"median_blend_s", pct(t, 0.5)}};
    }
  std::printf(
      "(medians over stations; +comp: per-photo gains and the lens's vignetting estimated "
      "from the overlaps)\n\n");
  for (const std::string& src : sources)
    std::printf(
        "%-10s photos textured %d of %d; seen cells the true camera cannot see (occluded by "
        "> 15 cm):\n%-10s   %d whose occluder also covers the rays 1 px to each side, %d in "
        "all\n%-10s cells declared hidden: %d, of which the true camera sees (nothing nearer "
        "by 5 cm) %d\n",
        src.c_str(), layers_used[src], photos_total[src], "", violations[src],
        strict_violations[src], "", hidden_cells[src], false_hidden[src]);
  if (!zbuf_s["truth"].empty())
    std::printf(
        "\nPer photo (median over stations): Z-buffer %.3f s, re-projection %.3f s "
        "(paper Table 1a: 9 s and 5 s);\nonce per scan: grid, meshes, outlines and filled gaps "
        "%.3f s, of which the filled gaps %.3f s\n",
        pct(zbuf_s["truth"], 0.5), pct(reproj_s["truth"], 0.5), pct(grid_s["truth"], 0.5),
        pct(fill_s["truth"], 0.5));
  if (!memory.empty()) {
    std::printf(
        "\n`scanrig texture`, 12 photos of station 2000, true cameras (the whole command: "
        "reading,\nre-projection, compensation, blending, writing the texture and the "
        "three models):\n");
    std::printf("%-12s %5s %10s %20s %14s %6s %12s\n", "blending", "zoom", "blend s",
                "scanrig texture s", "peak RSS MiB", "exit", "paper s");
    const char* paper[] = {"4", "5", "88", "-", "-", "-"};
    int i = 0;
    for (const auto& m : memory)
      std::printf("%-12s %5d %10.3f %20.2f %14.0f %6d %12s\n", m["mode"].get<std::string>().c_str(),
                  m["zoom"].get<int>(), m["blend_s"].get<double>(), m["total_s"].get<double>(),
                  m["peak_rss_mib"].get<double>(), m["exit"].get<int>(), paper[std::min(i++, 5)]);
    std::printf("(paper Table 1b: blending of 12 photos on a Pentium III 850 MHz)\n");
  }
  summary["occlusion_violations"] = violations;
  summary["strict_occlusion_violations"] = strict_violations;
  summary["false_hidden"] = false_hidden;
  summary["hidden"] = hidden_cells;
  summary["memory"] = memory;
  std::ofstream(json_path) << nlohmann::json{{"summary", summary}, {"stations", per_station}}.dump(
                                  1)
                           << "\n";
  return 0;
}

#include "app/experiments/scene_stats.h"

#include <algorithm>
#include <cmath>
#include <iomanip>
#include <set>
#include <sstream>

#include "app/experiments/benchmark.h"
#include "core/geometry/error.h"
#include "datasets/simulator.h"

namespace oanbv {

bool SceneDensityOptions::IsValid(std::string* error) const {
  std::string e;
  if (!(cell >= 0.02 && cell <= 1))
    e = "cell must be in [0.02, 1] m";
  else if (!(low_height > 0 && tall_height >= low_height && tall_height < 5))
    e = "need 0 < low_height <= tall_height < 5 m";
  else if (!(near_radius > 0 && near_radius < 50))
    e = "near_radius must be in (0, 50) m";
  if (!e.empty() && error) *error = e;
  return e.empty();
}

SceneDensity MeasureSceneDensity(const SimScene& scene, const Eigen::Vector2d& person_xy,
                                 const SceneDensityOptions& o) {
  std::string error;
  if (!o.IsValid(&error)) throw InputError("scene density options", "", error);
  SceneDensity d;
  d.family = scene.options.family;
  d.env = scene.options.env;
  d.env_name = scene.env_name;
  d.seed = scene.options.seed;
  for (const SceneObject& ob : scene.objects)
    if (ob.kind != ObjectKind::kGround) ++d.objects[ToString(ob.kind)];
  const Eigen::Vector2d lo = scene.bounds.min(), hi = scene.bounds.max();
  const int nx = std::max(1, static_cast<int>(std::floor((hi.x() - lo.x()) / o.cell)));
  const int ny = std::max(1, static_cast<int>(std::floor((hi.y() - lo.y()) / o.cell)));
  long n = 0, low = 0, tall = 0, near = 0, near_low = 0, near_tall = 0;
  for (int iy = 0; iy < ny; ++iy)
    for (int ix = 0; ix < nx; ++ix) {
      const double x = lo.x() + (ix + 0.5) * o.cell, y = lo.y() + (iy + 0.5) * o.cell;
      const double g = scene.GroundHeightAt(x, y);
      const bool is_low = PenetrationDepth(scene, {x, y, g + o.low_height}, false) > 0;
      const bool is_tall = PenetrationDepth(scene, {x, y, g + o.tall_height}, false) > 0;
      const bool is_near = (Eigen::Vector2d(x, y) - person_xy).norm() <= o.near_radius;
      ++n;
      low += is_low;
      tall += is_tall;
      if (is_near) {
        ++near;
        near_low += is_low;
        near_tall += is_tall;
      }
    }
  d.area_m2 = static_cast<double>(n) * o.cell * o.cell;
  d.covered_low = static_cast<double>(low) / static_cast<double>(n);
  d.covered_tall = static_cast<double>(tall) / static_cast<double>(n);
  d.near_low = near ? static_cast<double>(near_low) / static_cast<double>(near) : 0;
  d.near_tall = near ? static_cast<double>(near_tall) / static_cast<double>(near) : 0;
  return d;
}

std::vector<SceneDensity> MeasureBenchScenes(const std::vector<SceneFamily>& families, int trials,
                                             uint32_t base_seed, const SceneDensityOptions& o) {
  if (trials < 1 || trials > 100000) throw InputError("--trials", "", "must be in [1, 100000]");
  std::vector<SceneDensity> rows;
  for (SceneFamily family : families)
    for (int t = 0; t < trials; ++t) {
      SimulatorOptions so;
      so.scene.family = family;
      so.scene.env = t % kNumSubEnvironments;
      so.scene.seed = TrialSeed(base_seed, family, t, 0);
      so.write_scene_meshes = false;
      const Simulator sim(so);
      if (!sim.human().ok) continue;
      rows.push_back(MeasureSceneDensity(sim.scene(), sim.human().centroid_in_world.head<2>(), o));
    }
  return rows;
}

namespace {

struct Mean {
  double sum = 0;
  int n = 0;
  void Add(double v) {
    sum += v;
    ++n;
  }
  double Get() const { return n ? sum / n : 0; }
};

struct Group {
  int scenes = 0;
  Mean area, low, tall, near_low, near_tall;
  std::map<std::string, Mean> per_100m2;  // objects per 100 m^2 by kind
};

}  // namespace

std::string SceneDensityMarkdown(const std::vector<SceneDensity>& rows,
                                 const SceneDensityOptions& o) {
  std::set<std::string> kinds;
  for (const auto& r : rows)
    for (const auto& [k, c] : r.objects) kinds.insert(k);
  std::ostringstream md;
  md << std::fixed << std::setprecision(1);
  md << "Scene densities: share of the walkable area (grid " << o.cell << " m) with a solid "
     << std::setprecision(2) << o.low_height << " m above the ground (the step height) and "
     << o.tall_height << " m above it (the camera height), over the whole scene and within "
     << std::setprecision(1) << o.near_radius << " m of the person. Means over scenes, %.\n\n";
  for (SceneFamily family : {SceneFamily::kIndoor, SceneFamily::kOutdoor}) {
    std::map<int, Group> by_env;
    Group all;
    std::string names[kNumSubEnvironments];
    for (const auto& r : rows) {
      if (r.family != family) continue;
      names[r.env] = r.env_name;
      for (Group* g : {&by_env[r.env], &all}) {
        ++g->scenes;
        g->area.Add(r.area_m2);
        g->low.Add(100 * r.covered_low);
        g->tall.Add(100 * r.covered_tall);
        g->near_low.Add(100 * r.near_low);
        g->near_tall.Add(100 * r.near_tall);
        for (const auto& k : kinds) {
          const auto it = r.objects.find(k);
          g->per_100m2[k].Add(100.0 * (it == r.objects.end() ? 0 : it->second) / r.area_m2);
        }
      }
    }
    if (all.scenes == 0) continue;
    md << "### " << ToString(family) << " (" << all.scenes << " scenes)\n\n"
       << "| env | scenes | area m² | solid at step height | solid at camera height | near the "
          "person, step | near the person, camera |\n|---|---|---|---|---|---|---|\n";
    auto line = [&](const std::string& name, const Group& g) {
      md << "| " << name << " | " << g.scenes << " | " << g.area.Get() << " | " << g.low.Get()
         << " | " << g.tall.Get() << " | " << g.near_low.Get() << " | " << g.near_tall.Get()
         << " |\n";
    };
    for (const auto& [env, g] : by_env) line(std::to_string(env) + " " + names[env], g);
    line("**all**", all);
    md << "\nObjects per 100 m² (mean over scenes):\n\n| kind | per 100 m² |\n|---|---|\n";
    md << std::setprecision(2);
    for (const auto& [k, m] : all.per_100m2)
      if (m.Get() > 0) md << "| " << k << " | " << m.Get() << " |\n";
    md << std::setprecision(1) << "\n";
  }
  return md.str();
}

std::string SceneDensityCsv(const std::vector<SceneDensity>& rows) {
  std::set<std::string> kinds;
  for (const auto& r : rows)
    for (const auto& [k, c] : r.objects) kinds.insert(k);
  std::ostringstream csv;
  csv << "family,env,env_name,seed,area_m2,covered_low,covered_tall,near_low,near_tall";
  for (const auto& k : kinds) csv << ",n_" << k;
  csv << "\n" << std::setprecision(6);
  for (const auto& r : rows) {
    csv << ToString(r.family) << "," << r.env << "," << r.env_name << "," << r.seed << ","
        << r.area_m2 << "," << r.covered_low << "," << r.covered_tall << "," << r.near_low << ","
        << r.near_tall;
    for (const auto& k : kinds) {
      const auto it = r.objects.find(k);
      csv << "," << (it == r.objects.end() ? 0 : it->second);
    }
    csv << "\n";
  }
  return csv.str();
}

}  // namespace oanbv

// wetbed-bench accuracy: speed against error (issue 6).
//
// One reference scene (the fluidized preset at phi 0.05, dry and wet Bo 10 /
// Lambda 0.0061, or the scene of --scene FILE) is run over a ladder of
// settings, each changing ONE setting of the reference:
//   grid      fluid cells of 9.2 dp / {4.5, 3, 2, 1.5, 1} = 2.04, 3.07, 4.6,
//             6.13, 9.2 dp (the study's grid study; the box is chosen so that
//             every one tiles it: 18.4, 36.8 or 55.2 dp wide);
//   dt_p      t_c / 100, t_c / 50, t_c / 25 (t_c the dry binary collision time);
//   substeps  5, 10, 20 particle steps per gas step (dt_g = substeps dt_p);
//   correction the 9.2 dp grid with H_dry and (wet scenes) H_wet = c_wet H_dry;
//             the uncorrected 9.2 dp grid is the grid ladder's last row;
//   sem_tol   8, 4, 2 and 1.2 times the SEM of the whole reference run (wet
//             rows stop no earlier than sem_min_time 0.5 s).
// The reference is the finest setting of every ladder at once (2.04 dp cells,
// t_c / 100, 5 sub-steps, no correction). It runs twice as long as the other
// rows (2 t_end), for the sem_tol rows; its statistics in the table are
// those of its first t_end (the window of the other rows, so that a bed that
// still drifts is compared over the same span) when that prefix is steady,
// else its whole run's; its cost is to t_end (its progress trace). The error of a
// setting is its steady mean slip / v_t minus the reference's, shown with both
// runs' standard errors (batch means, autocorrelation accounted for) so that a
// discretisation error can be told from noise: sigma = sqrt(SEM^2 + SEM_ref^2).
//
// sem_tol rows are not separate runs: a run with sem_tol stops at the first
// time-series sample where the steady-state analysis of the samples so far is
// steady with SEM < sem_tol (run_coupled.cpp). Runs are deterministic, so that
// run is exactly the reference run cut at that sample; the rows apply the same
// analysis (analyse_steady_state) to each prefix of the reference time series
// and take the cost at that simulated time from the reference's progress
// trace (linear between records 0.5 s of wall time apart). A tolerance never
// met is the reference run itself (it runs to its end): error 0, the full cost.
//
// Cost: with one thread, the CPU time of the process over the run (what its
// wall time is on an idle core: the project's two cores are shared, and a
// nice'd run's wall time grows with whatever else runs); with more threads,
// the wall time (CPU time would add the threads up). Both are reported.
//
// c_wet (H_wet = c_wet H_dry) is, as in the study, taken from the wet filtered
// drag: both reference runs sample the filtered drag for the one filter of
// odd k cells closest to 9.2 dp, and c_wet is the wet over the dry
// beta / beta_micro, per filtered-phi bin, averaged with the wet counts as
// weights over the bins both runs populate (--c-wet C fixes it instead).
//
// The ladder runs switch off what they do not measure: filtered drag sampling
// (except in the two reference runs, a few samples per run for c_wet) and
// snapshots; agglomerate sampling (wet, every v_t/g) stays, as in any job.
// The time series is sampled every 1 ms of simulated time (every 0.1 ms with
// --quick), rounded to whole gas steps, the same for every setting, so that
// the steady-state statistics see the same sampling.
#include <omp.h>
#include <sys/resource.h>
#include <sys/utsname.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <exception>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "bench_common.hpp"
#include "wetbed/dem/dem_engine.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/dem/material.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/run/run.hpp"
#include "wetbed/scene/scene.hpp"
#include "wetbed/analysis/steady_state.hpp"

namespace wetbed_bench {
namespace {

using namespace wetbed;
using Clock = std::chrono::steady_clock;

// Cell edges of the grid ladder in dp: 9.2 dp / {4.5, 3, 2, 1.5, 1}.
constexpr double kCoarseOverDp = 9.2;
const double kCellDivisors[] = {4.5, 3.0, 2.0, 1.5, 1.0};
constexpr int kGridLevels = 5;
// sem_tol rows: tolerances as multiples of the whole reference run's SEM
// (fixed tolerances were all above the SEM of the first steady sample, so
// every row cut at the same sample). 8, 4, 2: halvings; 1.2: near the SEM of
// the whole run, which its end reaches.
const double kSemTolFactors[] = {8.0, 4.0, 2.0, 1.2};
// Wet rows wait this long before sem_tol may stop them (sem_min_time, as
// docs/analysis.md advises for wet scenes: the agglomeration transient).
constexpr double kWetSemMinTime = 0.5;
constexpr double kRefFactor = 2.0;  // the reference runs to kRefFactor t_end

double seconds_since(Clock::time_point t0) { return std::chrono::duration<double>(Clock::now() - t0).count(); }

double clock_seconds(clockid_t clock) {
  timespec ts{};
  clock_gettime(clock, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}
double cpu_now() { return clock_seconds(CLOCK_PROCESS_CPUTIME_ID); }
// The calling thread's CPU time: a one-thread run's cost while other ladder
// runs share the process (--jobs).
double thread_cpu_now() { return clock_seconds(CLOCK_THREAD_CPUTIME_ID); }

// See the file comment: CPU time with one thread, wall time with more.
bool g_cost_is_cpu = true;
double cost_of(double wall, double cpu) { return g_cost_is_cpu ? cpu : wall; }
const char* cost_name() { return g_cost_is_cpu ? "CPU time" : "wall time"; }

std::string fmt(const char* f, double x) {
  char b[64];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

// One rung of a ladder: the reference with one setting changed.
struct Setting {
  std::string axis;  // reference, grid, dt_p, substeps, correction, sem_tol
  int grid = 0;      // index into kCellDivisors
  double tc_over_dt = 100.0;
  int substeps = 5;
  std::string correction = "none";
  double sem_tol = 0.0;  // sem_tol rows only
};

std::vector<Setting> ladder(bool wet) {
  std::vector<Setting> l;
  l.push_back({"reference"});
  for (int g = 1; g < kGridLevels; ++g) {
    Setting s{"grid"};
    s.grid = g;
    l.push_back(s);
  }
  for (double d : {50.0, 25.0}) {
    Setting s{"dt_p"};
    s.tc_over_dt = d;
    l.push_back(s);
  }
  for (int k : {10, 20}) {
    Setting s{"substeps"};
    s.substeps = k;
    l.push_back(s);
  }
  for (const char* c : {"dry-filtered", "wet-filtered"}) {
    if (!wet && std::string(c) == "wet-filtered") continue;  // H_wet is a wet scene's correction
    Setting s{"correction"};
    s.grid = kGridLevels - 1;
    s.correction = c;
    l.push_back(s);
  }
  return l;
}

// A scene of the study to run the ladder on.
struct SceneCase {
  std::string label;  // dry, wet
  Scene base;
  double t_end = 0.0;
};

struct Row {
  std::string scene, axis, name;
  double cell_over_dp = 0.0;
  int64_t n[3] = {0, 0, 0};
  double dt_p_over_tc = 0.0;
  int substeps = 0;
  std::string correction;
  double c_wet = 1.0;
  double sem_tol = 0.0;
  int reached = 1;  // sem_tol rows: 1 when the tolerance was met before the reference's end
  // wall, cpu: the whole run (sem_tol rows: to the cut); cost: comparable
  // between rows (the reference: to t_end, not to its own end).
  double t_simulated = 0.0, wall = 0.0, cpu = 0.0, cost = 0.0, speedup = 1.0;
  int64_t particles = 0, particle_steps = 0;
  double mean = 0.0, sem = 0.0, std = 0.0;
  int steady = 0;
  double steady_start = 0.0;
  int domain_limited = 0;
  double Z = 0.0;
  double error = 0.0, sigma = 0.0;
  // 1: |error| <= SEM_ref with the row's own SEM no larger than SEM_ref (it
  // resolves differences that small); 0: |error| - 2 sigma > SEM_ref (outside
  // beyond noise); -1: undecided (the row's noise is too large to tell),
  // and for rows that are not steady.
  int within = -1;
  double sem_min_time = 0.0;  // sem_tol rows: the wait before a cut
  double ref_full_mean = 0.0, ref_full_sem = 0.0, ref_full_Z = 0.0;  // the reference row: its whole run's (2 t_end)
  int ref_full_steady = 0;
  int ref_window = 0;  // the reference row: 1 when its statistics are its first t_end's, 0 its whole run's
  double seconds_dem = 0.0;
};

struct Options {
  bool quick = false;
  std::string scene_file, out = "docs", box = "small";
  std::optional<double> t_end, c_wet;
  int jobs = 1;  // ladder runs at once (each with one thread)
  std::string memory_probe;  // hidden: run one preset and print its peak memory
};

// ---------------------------------------------------------------- scenes

double box_width(const std::string& box, double dp) {
  if (box == "small") return 18.4 * dp;
  if (box == "medium") return 36.8 * dp;
  if (box == "study") return 0.008;  // Table 1 (55.17 dp: 27, 18, 12, 9, 6 cells)
  throw SceneError("--box expects small, medium or study, got '" + box + "'");
}

// The scene of one setting: the base scene's keys with the grid, time steps,
// sampling, correction and analysis keys replaced.
Scene scene_for(const SceneCase& sc, const Setting& st, double c_wet, double sample_interval, bool filter) {
  std::map<std::string, SceneValue> v = sc.base.values;
  const double dp = sc.base.real("dp");
  const double Lx = sc.base.real("Lx"), Ly = sc.base.real("Ly"), Lz = sc.base.real("Lz");
  const double target = kCoarseOverDp / kCellDivisors[st.grid] * dp;
  const auto cells = [&](double L) { return std::max<int64_t>(1, std::llround(L / target)); };
  v["cell_size"] = 0.0;
  v["Nx"] = cells(Lx);
  v["Ny"] = cells(Ly);
  v["Nz"] = cells(Lz);
  const double dt_p = collision_time(sc.base.material()) / st.tc_over_dt;
  const double dt_g = dt_p * st.substeps;
  v["dt_p"] = dt_p;
  v["dt_g"] = dt_g;
  v["output_every"] = int64_t{st.substeps} * std::max<int64_t>(1, std::llround(sample_interval / dt_g));
  v["t_end"] = st.axis == "reference" ? kRefFactor * sc.t_end : sc.t_end;
  v["sem_tol"] = 0.0;
  v["drag_correction"] = st.correction;
  v["c_wet"] = c_wet;
  v["snapshot_every"] = 0.0;
  v["filter_cells"] = std::string("");
  if (filter) {
    // The one odd filter closest to the coarse cell (9.2 dp), for c_wet.
    const double h = Lx / static_cast<double>(std::get<int64_t>(v["Nx"]));
    const int64_t nmin = std::min({std::get<int64_t>(v["Nx"]), std::get<int64_t>(v["Ny"]), std::get<int64_t>(v["Nz"])});
    int best = 1;
    for (int k = 1; k <= nmin; k += 2)
      if (std::abs(k * h - kCoarseOverDp * dp) < std::abs(best * h - kCoarseOverDp * dp)) best = k;
    v["filter_cells"] = std::to_string(best);
    v["filter_every"] = std::max(dt_g, 10.0 * sample_interval);
  }
  try {
    return make_scene(sc.base.preset, v);
  } catch (const SceneError& e) {
    throw SceneError("ladder setting " + st.axis + " (cells of about " + fmt("%.3g", target / dp) +
                     " dp) does not fit the scene's box: " + e.what());
  }
}

// ---------------------------------------------------------------- runs

struct Outcome {
  RunResult result;
  struct Point {
    double time, wall, cpu;  // s simulated, s since the run started
  };
  std::vector<Point> trace;
  double wall = 0.0, cpu = 0.0;
};

Outcome run_one(const Scene& scene, int threads, const std::string& what) {
  Outcome o;
  o.trace.push_back({0.0, 0.0, 0.0});
  // One OpenMP thread runs on the calling thread, so its CPU time is the run's.
  const auto cpu = threads == 1 ? thread_cpu_now : cpu_now;
  const double cpu0 = cpu();
  const auto wall0 = Clock::now();
  RunOptions opt;
  opt.threads = threads;
  opt.progress_interval_s = 0.5;
  auto last_print = Clock::now();
  opt.progress = [&](const Progress& p) {
    o.trace.push_back({p.time, seconds_since(wall0), cpu() - cpu0});
    if (seconds_since(last_print) >= 30.0) {
      last_print = Clock::now();
      std::fprintf(stderr, "    %s: t %.4g / %.4g s, wall %.0f s, slip/v_t %.4f%s\n", what.c_str(), p.time, p.t_end,
                   p.wall_seconds, p.slip_over_vt, p.steady ? " (steady)" : "");
    }
  };
  o.result = run_scene(scene, opt);
  o.wall = seconds_since(wall0);
  o.cpu = cpu() - cpu0;
  return o;
}

// Wall and CPU time at simulated time t, linear between trace points.
std::pair<double, double> cost_at(const std::vector<Outcome::Point>& trace, double t) {
  for (size_t k = 1; k < trace.size(); ++k) {
    const auto& a = trace[k - 1];
    const auto& b = trace[k];
    if (t <= b.time) {
      const double f = b.time > a.time ? (t - a.time) / (b.time - a.time) : 1.0;
      return {a.wall + f * (b.wall - a.wall), a.cpu + f * (b.cpu - a.cpu)};
    }
  }
  return {trace.back().wall, trace.back().cpu};
}

Row row_from(const SceneCase& sc, const Setting& st, const Scene& scene, const Outcome& o) {
  const Summary& s = o.result.summary;
  Row r;
  r.scene = sc.label;
  r.axis = st.axis;
  r.cell_over_dp = s.number("cell_size_over_dp");
  r.n[0] = scene.integer("Nx");
  r.n[1] = scene.integer("Ny");
  r.n[2] = scene.integer("Nz");
  r.dt_p_over_tc = scene.real("dt_p") / collision_time(scene.material());
  r.substeps = static_cast<int>(s.number("substeps"));
  r.correction = st.correction;
  r.c_wet = scene.real("c_wet");
  r.t_simulated = s.number("t_end_s");
  r.wall = o.wall;
  r.cpu = o.cpu;
  r.cost = cost_of(r.wall, r.cpu);
  r.particles = static_cast<int64_t>(s.number("particles"));
  r.particle_steps = static_cast<int64_t>(s.number("particle_steps"));
  r.mean = s.number("slip_over_vt_mean");
  r.sem = s.number("slip_over_vt_sem");
  r.std = s.number("slip_over_vt_std");
  r.steady = static_cast<int>(s.number("steady"));
  r.steady_start = s.number("steady_start_s");
  r.domain_limited = static_cast<int>(s.number("domain_limited"));
  r.Z = s.number("Z_mean");
  r.seconds_dem = s.number("seconds_dem");
  std::ostringstream n;
  if (st.axis == "reference") n << "reference";
  else if (st.axis == "grid") n << "cell " << fmt("%.3g", r.cell_over_dp) << " dp";
  else if (st.axis == "dt_p") n << "dt_p t_c/" << fmt("%g", st.tc_over_dt);
  else if (st.axis == "substeps") n << st.substeps << " substeps";
  else if (st.axis == "correction") n << "9.2 dp + " << (st.correction == "dry-filtered" ? "H_dry" : "H_wet");
  r.name = n.str();
  return r;
}

// The reference row's statistics over [0, t_end], the window every other
// row has (a bed that still drifts would otherwise be compared over another
// span), when that window is steady; its whole run's (to 2 t_end) are kept
// for the sem_tol rows, and stay the row's when the window is not steady.
// Z = 2 bridges / particles, averaged over samples [first, last].
double mean_Z(const TimeSeries& ts, size_t first, size_t last, int64_t particles) {
  if (last < first || last >= ts.size()) return 0.0;
  double z = 0.0;
  for (size_t j = first; j <= last; ++j) z += 2.0 * static_cast<double>(ts.bridges[j]);
  return z / (static_cast<double>(last - first + 1) * static_cast<double>(std::max<int64_t>(1, particles)));
}

void use_window_to(Row& r, const TimeSeries& ts, double t_end) {
  r.ref_full_mean = r.mean;
  r.ref_full_sem = r.sem;
  r.ref_full_steady = r.steady;
  r.ref_full_Z = r.Z;
  std::vector<double> t, x;
  for (size_t i = 0; i < ts.size() && ts.time[i] <= t_end * (1.0 + 1e-9); ++i) {
    t.push_back(ts.time[i]);
    x.push_back(ts.slip_over_vt[i]);
  }
  const SteadyStats st = t.size() >= 2 ? analyse_steady_state(t, x) : SteadyStats{};
  if (st.steady) {
    r.mean = st.mean;
    r.sem = st.sem;
    r.std = st.std;
    r.steady_start = st.start_time;
    r.Z = mean_Z(ts, st.start_index, t.size() - 1, r.particles);
    r.ref_window = 1;
  }
  // Otherwise (the dry bed's 1 s is often too short for the steady test) the
  // whole run's statistics stay: a yardstick over another span is better
  // than none, and the report says which one it is.
}

// A row's error against its scene's reference, with both standard errors.
void set_error(Row& r, const Row& ref) {
  r.error = r.mean - ref.mean;
  r.speedup = ref.cost / r.cost;
  if (r.axis == "reference") {  // the zero of the errors
    r.sigma = 0.0;
    r.within = 1;
    return;
  }
  // An unsteady row has no SEM: no sigma (NaN, an empty CSV field) and no verdict.
  r.sigma = r.steady && ref.steady ? std::sqrt(r.sem * r.sem + ref.sem * ref.sem) : NAN;
  if (!r.steady || !ref.steady) r.within = -1;
  else if (std::abs(r.error) <= ref.sem && r.sem <= ref.sem) r.within = 1;
  else if (std::abs(r.error) - 2.0 * r.sigma > ref.sem) r.within = 0;
  else r.within = -1;
}

// The sem_tol rows from the reference run (see the file comment): the
// tolerances are multiples of the whole reference run's SEM (ref.ref_full_sem),
// and a wet row may stop only from min_time on (sem_min_time).
std::vector<Row> sem_tol_rows(const Row& ref, const Outcome& o, double min_time) {
  const TimeSeries& ts = o.result.timeseries;
  const size_t levels = std::size(kSemTolFactors);
  std::vector<Row> rows;
  std::vector<std::optional<size_t>> stop(levels);
  std::vector<SteadyStats> at(levels);
  std::vector<double> tol(levels);
  for (size_t k = 0; k < levels; ++k) tol[k] = kSemTolFactors[k] * ref.ref_full_sem;
  std::vector<double> t, x;
  for (size_t i = 0; i < ts.size(); ++i) {
    t.push_back(ts.time[i]);
    x.push_back(ts.slip_over_vt[i]);
    bool open = false;
    for (const auto& s : stop) open |= !s.has_value();
    if (!open) break;
    if (i + 1 < 2 || ts.time[i] < min_time) continue;
    const SteadyStats st = analyse_steady_state(t, x);
    if (!st.steady) continue;
    for (size_t k = 0; k < levels; ++k)
      if (!stop[k] && st.sem < tol[k]) {
        stop[k] = i;
        at[k] = st;
      }
  }
  for (size_t k = 0; k < levels; ++k) {
    Row r = ref;
    r.axis = "sem_tol";
    r.sem_tol = tol[k];
    r.sem_min_time = min_time;
    r.name = "sem_tol " + fmt("%.3g", tol[k]) + " (" + fmt("%g", kSemTolFactors[k]) + " SEM_ref)";
    if (stop[k]) {
      const size_t i = *stop[k];
      r.reached = 1;
      r.t_simulated = ts.time[i];
      std::tie(r.wall, r.cpu) = cost_at(o.trace, ts.time[i]);
      r.cost = cost_of(r.wall, r.cpu);
      r.particle_steps = static_cast<int64_t>(std::llround(static_cast<double>(ref.particle_steps) * ts.time[i] /
                                                           std::max(ref.t_simulated, 1e-300)));
      r.mean = at[k].mean;
      r.sem = at[k].sem;
      r.std = at[k].std;
      r.steady = 1;
      r.steady_start = at[k].start_time;
      r.Z = mean_Z(ts, at[k].start_index, i, ref.particles);  // over the cut's own steady window
    } else {
      // Never met: such a run goes on to its end, the whole reference run.
      r.reached = 0;
      r.t_simulated = ref.t_simulated;
      r.cost = cost_of(ref.wall, ref.cpu);
      r.mean = ref.ref_full_mean;
      r.sem = ref.ref_full_sem;
      r.steady = ref.ref_full_steady;
      r.Z = ref.ref_full_Z;
    }
    rows.push_back(r);
  }
  return rows;
}

// c_wet from the reference runs' filtered drag (see the file comment).
struct CWet {
  double value = 1.0;
  bool measured = false;
  std::string note;
};

CWet measure_c_wet(const RunResult& dry, const RunResult& wet) {
  CWet c;
  if (!dry.has_filtered_drag || !wet.has_filtered_drag || dry.filtered_drag.filter_cells.empty() ||
      wet.filtered_drag.filter_cells.empty()) {
    c.note = "no filtered-drag samples in a reference run; c_wet = 1";
    return c;
  }
  const FilteredDragTable &d = dry.filtered_drag, &w = wet.filtered_drag;
  const size_t bins = std::min(d.phi_bins.size(), w.phi_bins.size()) - 1;
  double num = 0.0, den = 0.0;
  int used = 0;
  for (size_t b = 0; b < bins; ++b) {
    if (d.count[b] <= 0 || w.count[b] <= 0 || d.beta_over_micro[b] <= 0.0 || w.beta_over_micro[b] <= 0.0) continue;
    num += static_cast<double>(w.count[b]) * w.beta_over_micro[b] / d.beta_over_micro[b];
    den += static_cast<double>(w.count[b]);
    ++used;
  }
  if (den <= 0.0) {
    c.note = "no filtered-phi bin populated by both reference runs; c_wet = 1";
    return c;
  }
  c.value = num / den;
  c.measured = true;
  c.note = "wet over dry beta/beta_micro for the " + std::to_string(d.filter_cells[0]) + "-cell filter (" +
           fmt("%.3g", d.filter_size_over_dp[0]) + " dp) of the reference grid, over " + std::to_string(used) +
           " filtered-phi bins weighted by the wet counts (" + std::to_string(d.snapshots) + " dry and " +
           std::to_string(w.snapshots) + " wet samples in the steady windows)";
  return c;
}

// ---------------------------------------------------------------- model-only-what-is-needed

struct VariantCost {
  std::string where, variant, kernel;
  int64_t particles = 0, steps = 0;
  double ns_per_particle_step = 0.0;
  double contacts_per_particle = 0.0, bridges_per_particle = 0.0;
};

VariantCost time_engine(const std::string& where, const std::string& variant, const DemSettings& ds,
                        const ParticleInit& init, int64_t warmup, int64_t steps, int repeats) {
  std::vector<double> walls;
  VariantCost v;
  for (int r = 0; r < repeats; ++r) {
    auto engine = make_dem_engine(ds, init);
    engine->step(warmup);
    const auto t0 = Clock::now();
    const double c0 = cpu_now();
    engine->step(steps);
    walls.push_back(cost_of(seconds_since(t0), cpu_now() - c0));
    const auto d = engine->diagnostics();
    const double n = static_cast<double>(engine->particle_count());
    v.particles = engine->particle_count();
    v.contacts_per_particle = 2.0 * static_cast<double>(d.contacts) / n;
    v.bridges_per_particle = 2.0 * static_cast<double>(d.bridges) / n;
    v.kernel = engine->variant();
  }
  std::sort(walls.begin(), walls.end());
  v.where = where;
  v.variant = variant;
  v.steps = steps;
  v.ns_per_particle_step = 1e9 * walls[walls.size() / 2] / (static_cast<double>(v.particles) * steps);
  return v;
}

DemSettings variant_settings(DemSettings ds, const std::string& variant, const Scene& wet_like) {
  if (variant == "dry") {
    ds.liquid = LiquidSettings{};
    return ds;
  }
  const DemSettings w = wet_like.dem_settings();
  ds.liquid = w.liquid;
  ds.liquid.model = variant == "wet LT" ? LiquidModel::Transfer : LiquidModel::ConstantVolume;
  return ds;
}

struct MemoryProbe {
  std::string preset;
  int64_t particles = 0, gas_cells = 0;
  double peak_mib = 0.0;
};

double peak_rss_mib() {
  std::ifstream in("/proc/self/status");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("VmHWM:", 0) == 0) return std::atof(line.c_str() + 6) / 1024.0;
  return 0.0;
}

// The memory probe's scene: the preset in the given box at phi 0.05, a few steps.
Scene probe_scene(const std::string& preset, double Lx, double dp) {
  if (preset == "binary-collision") return make_scene(Preset::BinaryCollision, {});
  if (preset == "homogeneous-cooling")
    return make_scene(Preset::HomogeneousCooling,
                      {{"Lx", Lx}, {"Ly", 4 * Lx}, {"Lz", Lx}, {"phi", 0.05}, {"t_end", 10e-6}});
  if (preset == "fluidized") {
    const int64_t nx = std::llround(Lx / (kCoarseOverDp / 3.0 * dp));  // 3.07 dp cells
    return make_scene(Preset::Fluidized, {{"Lx", Lx}, {"Ly", 4 * Lx}, {"Lz", Lx}, {"Nx", nx}, {"Ny", 4 * nx},
                                          {"Nz", nx}, {"phi", 0.05}, {"t_end", 2e-5}, {"output_every", int64_t{10}},
                                          {"filter_cells", std::string("")}});
  }
  throw SceneError("--memory-probe expects none, binary-collision, homogeneous-cooling or fluidized, got '" + preset +
                   "'");
}

// Runs `wetbed-bench accuracy --memory-probe PRESET` in a fresh process (so
// that its peak resident memory is that preset's alone) and reads its line.
MemoryProbe probe_memory(const std::string& preset, const std::string& box) {
  char exe[4096];
  const ssize_t len = readlink("/proc/self/exe", exe, sizeof exe - 1);
  if (len <= 0) throw SolverError("cannot find the bench executable (/proc/self/exe) for the memory probe");
  exe[len] = 0;
  const std::string cmd = std::string("'") + exe + "' accuracy --threads 1 --box " + box + " --memory-probe " + preset;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) throw SolverError("cannot run the memory probe: " + cmd);
  char buf[512] = {0};
  std::string out;
  while (std::fgets(buf, sizeof buf, p)) out += buf;
  if (pclose(p) != 0) throw SolverError("memory probe failed: " + cmd + "\n" + out);
  MemoryProbe m;
  m.preset = preset;
  long long parts = 0, cells = 0;
  double mib = 0.0;
  if (std::sscanf(out.c_str(), "particles %lld gas_cells %lld peak_mib %lf", &parts, &cells, &mib) != 3)
    throw SolverError("memory probe printed '" + out + "'");
  m.particles = parts;
  m.gas_cells = cells;
  m.peak_mib = mib;
  return m;
}

int memory_probe_main(const Options& o) {
  const double dp = 1.45e-4;
  int64_t parts = 0, cells = 0;
  if (o.memory_probe != "none") {
    const Scene s = probe_scene(o.memory_probe, box_width(o.box, dp), dp);
    const RunResult r = run_scene(s, RunOptions{});
    parts = static_cast<int64_t>(r.summary.number("particles"));
    // DEM-only runs never build a gas grid, so their summary has no gas_cells.
    const SummaryItem* g = r.summary.find("gas_cells");
    cells = g ? static_cast<int64_t>(r.summary.number("gas_cells")) : 0;
  }
  std::printf("particles %lld gas_cells %lld peak_mib %.3f\n", static_cast<long long>(parts),
              static_cast<long long>(cells), peak_rss_mib());
  return 0;
}

struct FilterCost {
  std::string mode;
  double wall = 0.0;
  int64_t samples = 0, gas_steps = 0;
};

// ---------------------------------------------------------------- output

std::string machine_text(int threads) {
  std::string cpu = "unknown CPU";
  std::ifstream in("/proc/cpuinfo");
  std::string line;
  while (std::getline(in, line))
    if (line.rfind("model name", 0) == 0) {
      cpu = line.substr(line.find(':') + 2);
      break;
    }
  utsname u{};
  uname(&u);
  std::ostringstream o;
  errno = 0;
  const int nice_value = getpriority(PRIO_PROCESS, 0);
  o << cpu << ", " << sysconf(_SC_NPROCESSORS_ONLN) << " cores online, " << u.sysname << " " << u.release << " "
    << u.machine << "; " << threads << " OpenMP thread" << (threads == 1 ? "" : "s") << ", nice " << nice_value
    << "; solver " << solver_version();
  return o.str();
}

std::string load_average() {
  std::ifstream in("/proc/loadavg");
  double a = 0.0;
  return in >> a ? fmt("%.2f", a) : std::string("unknown");
}

std::string utc_now() {
  const std::time_t t = std::time(nullptr);
  char b[64];
  std::strftime(b, sizeof b, "%Y-%m-%d %H:%M UTC", std::gmtime(&t));
  return b;
}

void write_csv(const std::string& path, const std::vector<Row>& rows) {
  std::ofstream f(path);
  f << "scene,axis,setting,cell_over_dp,Nx,Ny,Nz,dt_p_over_tc,substeps,drag_correction,c_wet,sem_tol,reached,"
       "t_simulated_s,wall_s,cpu_s,cost_s,speedup,particles,particle_steps,slip_over_vt_mean,slip_over_vt_sem,slip_over_vt_std,"
       "steady,steady_start_s,domain_limited,Z_mean,error,error_sigma,within_ref_sem,sem_min_time_s\n";
  char b[1024];
  for (const Row& r : rows) {
    // error_sigma is empty for a row without a SEM (not steady).
    const std::string sigma = std::isnan(r.sigma) ? std::string() : fmt("%.6g", r.sigma);
    std::snprintf(b, sizeof b,
                  "%s,%s,%s,%.6g,%lld,%lld,%lld,%.6g,%d,%s,%.6g,%.6g,%d,%.6g,%.6g,%.6g,%.6g,%.6g,%lld,%lld,%.8g,%.6g,%.6g,%d,"
                  "%.6g,%d,%.6g,%.6g,%s,%d,%g\n",
                  r.scene.c_str(), r.axis.c_str(), r.name.c_str(), r.cell_over_dp, static_cast<long long>(r.n[0]),
                  static_cast<long long>(r.n[1]), static_cast<long long>(r.n[2]), r.dt_p_over_tc, r.substeps,
                  r.correction.c_str(), r.c_wet, r.sem_tol, r.reached, r.t_simulated, r.wall, r.cpu, r.cost, r.speedup,
                  static_cast<long long>(r.particles), static_cast<long long>(r.particle_steps), r.mean, r.sem, r.std,
                  r.steady, r.steady_start, r.domain_limited, r.Z, r.error, sigma.c_str(), r.within, r.sem_min_time);
    f << b;
  }
  if (!f) throw SolverError("cannot write " + path);
}

void write_plot(const std::string& path, const std::vector<Row>& rows, const std::string& wet_title) {
  const std::string script_path = path + ".gp.tmp";
  {
    std::ofstream g(script_path);
    g << "set terminal pngcairo size 1500,700 font ',10'\n"
      << "set output '" << path << "'\n"
      << "set xlabel '" << cost_name() << " of the run, s (log)'\n"
      << "set ylabel 'error in slip / v_t'\n"
      << "set termoption noenhanced\nset logscale x\nset grid\nset key top right\nset xzeroaxis lt -1\n"
      << "set offsets graph 0.05, graph 0.15, graph 0.05, graph 0.05\n";
    // Inline data blocks; an empty one is left out of the plot (gnuplot 5.4
    // crashes on a labels plot of no points).
    std::map<std::string, int> points;
    for (const std::string scene : {"dry", "wet"})
      for (const bool cuts : {false, true}) {
        const std::string name = scene + (cuts ? "_sem" : "");
        int& n = points[name];
        g << "$" << name << " << EOD\n";
        for (const Row& r : rows)
          if (r.scene == scene && (cuts ? r.axis == "sem_tol" && r.reached : r.axis != "sem_tol")) {
            // No bar for a row without a SEM (an unsteady row's sigma is not defined).
            g << r.cost << " " << r.error << " " << (std::isnan(r.sigma) ? 0.0 : r.sigma) << " \"" << r.name << "\"\n";
            ++n;
          }
        g << "EOD\n";
      }
    // One panel per scene; reached sem_tol rows drawn apart (they are cuts of the reference run).
    g << "set multiplot layout 1,2 title 'Speed against error: steady slip / v_t minus the reference (the finest "
         "setting); bars: sqrt(SEM^2 + SEM_ref^2)'\n";
    for (const std::string scene : {"dry", "wet"}) {
      const std::string colour = scene == "dry" ? "#1f77b4" : "#d62728";
      std::vector<std::string> parts;
      if (points[scene] > 0) {
        parts.push_back("$" + scene + " using 1:2:3 with yerrorbars pt 7 ps 1.2 lc rgb '" + colour + "' title 'ladder'");
        parts.push_back("$" + scene + " using 1:2:(stringcolumn(4)) with labels left offset 0.7,0.5 font ',8' tc rgb '" +
                        colour + "' notitle");
      }
      if (points[scene + "_sem"] > 0) {
        parts.push_back("$" + scene + "_sem using 1:2:3 with yerrorbars pt 6 ps 1.2 lc rgb '#555555' title 'sem_tol cuts'");
        parts.push_back("$" + scene +
                        "_sem using 1:2:(stringcolumn(4)) with labels left offset 0.7,-0.5 font ',8' tc rgb '#555555' "
                        "notitle");
      }
      g << "set title '" << (scene == "dry" ? std::string("dry") : wet_title) << "'\n";
      if (parts.empty()) {
        g << "set label 1 'no runs' at graph 0.5, graph 0.5 center\nplot [1:10] [-1:1] NaN notitle\nunset label 1\n";
        continue;
      }
      g << "plot ";
      for (size_t k = 0; k < parts.size(); ++k) g << (k ? ", " : "") << parts[k];
      g << "\n";
    }
    g << "unset multiplot\n";
  }
  const std::string cmd = "gnuplot '" + script_path + "' 2>&1";
  FILE* p = popen(cmd.c_str(), "r");
  std::string out;
  char buf[512];
  while (p && std::fgets(buf, sizeof buf, p)) out += buf;
  const int rc = p ? pclose(p) : -1;
  if (rc != 0) throw SolverError("gnuplot failed writing " + path + " (script kept: " + script_path + "): " + out);
  std::filesystem::remove(script_path);
}

std::string pm(double mean, double sem) { return fmt("%.4f", mean) + " ± " + fmt("%.4f", sem); }

}  // namespace

int bench_accuracy(const std::vector<std::string>& args) {
  CommonArgs c;
  c.Bo = 10.0;
  c.Lambda = 0.0061;
  c.steps = -1;
  Options o;
  BenchArgs cli("accuracy");
  cli.add_common(c);
  for (const char* v : {"--scene", "--out", "--box", "--t-end", "--c-wet", "--jobs", "--memory-probe"}) cli.value(v);
  cli.flag("--quick");
  if (!cli.parse(args)) return 0;
  if (cli.given("--scene")) o.scene_file = cli.text("--scene");
  o.quick = cli.given("--quick");
  if (cli.given("--out")) o.out = cli.text("--out");
  if (cli.given("--box")) o.box = cli.text("--box");
  if (cli.given("--t-end")) o.t_end = cli.number("--t-end");
  if (cli.given("--c-wet")) o.c_wet = cli.number("--c-wet");
  if (cli.given("--jobs")) o.jobs = static_cast<int>(cli.whole("--jobs", 1, 64));
  if (cli.given("--memory-probe")) o.memory_probe = cli.text("--memory-probe");
  if (!o.memory_probe.empty()) return memory_probe_main(o);
  const int threads = c.threads > 0 ? c.threads : omp_get_max_threads();
  g_cost_is_cpu = threads == 1;
  if (o.jobs < 1 || o.jobs > 64)
    throw SceneError("--jobs " + std::to_string(o.jobs) + ": expected 1 to 64 ladder runs at once");
  if (o.jobs > 1 && threads != 1)
    throw SceneError("--jobs " + std::to_string(o.jobs) + " needs --threads 1 (each run then has one thread and "
                     "its CPU time is its cost); got --threads " + std::to_string(threads));
  const auto t_start = Clock::now();
  const std::string load_start = load_average();
  const double cpu_start = cpu_now();

  // Fail before hours of runs, not after.
  if (std::system("command -v gnuplot > /dev/null 2>&1") != 0)
    throw SolverError("gnuplot not found on PATH: the plot needs it (apt-get install gnuplot-nox; scripts/setup.sh "
                      "installs it)");
  std::filesystem::create_directories(o.out);

  const double sample_interval = o.quick ? 1e-4 : 1e-3;
  std::vector<SceneCase> cases;
  if (!o.scene_file.empty()) {
    Scene s = load_scene_file(o.scene_file);
    if (!has_gas(s.preset)) throw SceneError(o.scene_file + ": the accuracy ladder needs a gas preset (fluidized)");
    const double t_end = o.t_end.value_or(s.real("t_end"));
    cases.push_back({s.wet() ? "wet" : "dry", s, t_end});
  } else {
    const double dp = 1.45e-4;
    const double Lx = box_width(o.box, dp);
    std::map<std::string, SceneValue> v = {{"phi", c.phi},     {"seed", c.seed},           {"Lx", Lx},
                                           {"Ly", 4.0 * Lx},   {"Lz", Lx},                 {"Nx", int64_t{2}},
                                           {"Ny", int64_t{8}}, {"Nz", int64_t{2}}};
    // Default t_end (small box, measured on trial runs): the dry slip
    // settles within ~0.02 s, but with an integrated autocorrelation time of
    // ~13 ms the batch-means SEM needs about 25 of those in the window
    // (5 batches of 5 tau), so the steady test passes only now and then
    // below ~0.6 s; the wet bed agglomerates over ~0.08 s and decorrelates
    // faster (~8 ms), steady now and then from ~0.3 s, reliably from ~0.5 s.
    // A first full ladder at 0.5 s (dry) / 0.4 s (wet) left 6 of 9 dry and 8
    // of 10 wet rows unsteady, so the rows get 1.0 s (dry) and 0.7 s (wet),
    // the references twice that: about 100 minutes of CPU (the wet DEM
    // costs ~4 x the dry per particle-step in agglomerates: the wet ladder is
    // most of it), 65 minutes of wall time with --jobs 2 on two shared cores.
    // Rows that are still not steady say so (the committed report,
    // docs/speed-vs-error.md, counts them).
    cases.push_back({"dry", make_scene(Preset::Fluidized, v), o.t_end.value_or(o.quick ? 0.002 : 1.0)});
    v["Bo"] = c.Bo;
    v["Lambda"] = c.Lambda;
    cases.push_back({"wet", make_scene(Preset::Fluidized, v), o.t_end.value_or(o.quick ? 0.002 : 0.7)});
  }

  // ---- the ladder
  // Every (scene, setting) is one task. With --jobs J, J tasks run at once,
  // each in its own thread with one OpenMP thread; results do not depend on
  // J (each run is deterministic), only the wall time does. The references
  // go first (the wet one, the longest, before the dry one); H_wet's row
  // waits for both (c_wet comes from their filtered drag).
  struct Task {
    size_t scene = 0;
    Setting setting;
    size_t order = 0;  // position in the report
    bool done = false;
    std::optional<Outcome> outcome;
    std::optional<Scene> scene_run;
  };
  std::vector<Task> tasks;
  for (size_t k = 0; k < cases.size(); ++k)
    for (const Setting& st : ladder(cases[k].base.wet())) {
      Task t;
      t.scene = k;
      t.setting = st;
      t.order = tasks.size();
      tasks.push_back(std::move(t));
    }
  std::vector<size_t> queue;  // task indices, in the order they are started
  for (int pass = 0; pass < 2; ++pass)
    for (size_t k = cases.size(); k-- > 0;)
      for (const Task& t : tasks)
        if (t.scene == k && (t.setting.axis == "reference") == (pass == 0)) queue.push_back(t.order);
  CWet c_wet;
  if (o.c_wet) {
    c_wet.value = *o.c_wet;
    c_wet.measured = false;
    c_wet.note = "given with --c-wet";
  } else if (cases.size() < 2) {
    c_wet.note = "one scene only (--scene), no dry reference to compare with; c_wet = 1 (give --c-wet)";
  }
  const bool filter_refs = !o.c_wet && cases.size() == 2;
  const auto ref_of = [&](size_t scene) -> const Task* {
    for (const Task& t : tasks)
      if (t.scene == scene && t.setting.axis == "reference") return &t;
    return nullptr;
  };
  const auto needs_refs = [&](const Task& t) { return t.setting.correction == "wet-filtered" && filter_refs; };
  const auto refs_done = [&]() {
    for (size_t k = 0; k < cases.size(); ++k)
      if (!ref_of(k)->done) return false;
    return true;
  };
  const std::string base = (std::filesystem::path(o.out) / "speed-vs-error").string();
  const std::string partial_csv = base + ".partial.csv";
  std::mutex mutex;
  std::condition_variable changed;
  size_t next_in_queue = 0, started = 0;
  std::exception_ptr failure;
  std::vector<Row> raw(tasks.size());
  // A row with its error against the reference (when that has finished).
  const auto finished_row = [&](const Task& t) {
    Row r = raw[t.order];
    const Task* ref = ref_of(t.scene);
    if (ref->done) {
      set_error(r, raw[ref->order]);
    }
    return r;
  };
  const auto worker = [&]() {
    std::unique_lock<std::mutex> lock(mutex);
    for (;;) {
      // The first task not yet started (queue[next_in_queue..]) whose inputs are ready.
      size_t pick = queue.size();
      for (size_t q = next_in_queue; q < queue.size(); ++q) {
        const Task& t = tasks[queue[q]];
        if (!needs_refs(t) || refs_done()) {
          pick = q;
          break;
        }
      }
      if (failure || started == tasks.size()) return;
      if (pick == queue.size()) {
        changed.wait(lock);
        continue;
      }
      Task& t = tasks[queue[pick]];
      std::swap(queue[pick], queue[next_in_queue]);
      ++next_in_queue;
      ++started;
      const SceneCase& sc = cases[t.scene];
      const Setting& st = t.setting;
      try {
        if (needs_refs(t)) c_wet = measure_c_wet(ref_of(0)->outcome->result, ref_of(1)->outcome->result);
        t.scene_run = scene_for(sc, st, st.correction == "wet-filtered" ? c_wet.value : 1.0, sample_interval,
                                st.axis == "reference" && filter_refs);
      } catch (...) {
        failure = std::current_exception();
        changed.notify_all();
        return;
      }
      const Scene& scene = *t.scene_run;
      const std::string what = sc.label + " " + st.axis;
      std::fprintf(stderr, "[accuracy %zu/%zu] %s: cells %lldx%lldx%lld, dt_p %.3g s, %d substeps, %s%s, t_end %g s\n",
                   started, tasks.size(), what.c_str(), static_cast<long long>(scene.integer("Nx")),
                   static_cast<long long>(scene.integer("Ny")), static_cast<long long>(scene.integer("Nz")),
                   scene.real("dt_p"), st.substeps, st.correction.c_str(),
                   st.correction == "wet-filtered" ? (" (c_wet " + fmt("%.3g", c_wet.value) + ")").c_str() : "",
                   scene.real("t_end"));
      lock.unlock();
      std::optional<Outcome> out;
      try {
        out = run_one(scene, threads, what);
      } catch (...) {
        lock.lock();
        failure = std::current_exception();
        changed.notify_all();
        return;
      }
      lock.lock();
      Row r = row_from(sc, st, scene, *out);
      if (st.axis == "reference") {
        const auto [w, cpu] = cost_at(out->trace, sc.t_end);
        r.cost = cost_of(w, cpu);
        use_window_to(r, out->result.timeseries, sc.t_end);
      }
      raw[t.order] = r;
      t.outcome = std::move(out);
      t.done = true;
      r = finished_row(t);
      std::fprintf(stderr, "    -> %s %s (%s): wall %.1f s, CPU %.1f s, t %.4g s, slip/v_t %s%s%s\n",
                   sc.label.c_str(), r.name.c_str(), t.outcome->result.summary.text_or("physics_variant", "?").c_str(),
                   r.wall, r.cpu, r.t_simulated, pm(r.mean, r.sem).c_str(), r.steady ? " steady" : " NOT steady",
                   r.domain_limited ? ", domain-limited" : "");
      // Nothing measured is lost if a later run fails.
      std::vector<Row> so_far;
      for (const Task& d : tasks)
        if (d.done) so_far.push_back(finished_row(d));
      write_csv(partial_csv, so_far);
      if (st.axis != "reference") t.outcome.reset();  // only the references' results are needed later
      changed.notify_all();
    }
  };
  {
    const int jobs = std::clamp<int>(o.jobs, 1, static_cast<int>(tasks.size()));
    std::vector<std::thread> pool;
    for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
    for (auto& th : pool) th.join();
  }
  if (failure) std::rethrow_exception(failure);
  std::vector<Row> rows;
  std::map<std::string, Outcome> refs;
  for (size_t k = 0; k < cases.size(); ++k) {
    const Task* ref = ref_of(k);
    for (const Task& t : tasks)
      if (t.scene == k) rows.push_back(finished_row(t));
    const Row& ref_row = raw[ref->order];
    const double min_time = cases[k].label == "wet" ? std::min(kWetSemMinTime, cases[k].t_end) : 0.0;
    for (Row r : sem_tol_rows(ref_row, *ref->outcome, min_time)) {
      set_error(r, ref_row);
      std::fprintf(stderr, "    -> %s %s (from the reference's time series): %s, wall %.1f s, CPU %.1f s, slip/v_t %s\n",
                   cases[k].label.c_str(), r.name.c_str(), r.reached ? "reached" : "not reached by t_end", r.wall,
                   r.cpu, pm(r.mean, r.sem).c_str());
      rows.push_back(r);
    }
    refs.emplace(cases[k].label, std::move(*tasks[ref->order].outcome));
  }
  const double ladder_wall = seconds_since(t_start), ladder_cpu = cpu_now() - cpu_start;

  // ---- model only what a scene needs
  std::fprintf(stderr, "[accuracy] physics variants, memory, filtering\n");
  const int64_t steps = c.steps > 0 ? c.steps : o.quick ? 50 : 2000;
  const int64_t warmup = o.quick ? 10 : 100;
  const int repeats = o.quick ? 1 : 3;
  std::vector<VariantCost> costs;
  // The liquid of the wet variants: the wet case's, else Bo / Lambda of the options.
  Scene wet_like = make_scene(Preset::HomogeneousCooling, {{"Bo", c.Bo}, {"Lambda", c.Lambda}});
  for (const auto& sc : cases)
    if (sc.base.wet()) wet_like = sc.base;
  {
    // The `dem` bench scene: homogeneous cooling (granular gas, no gravity).
    std::map<std::string, SceneValue> v = {{"phi", c.phi}, {"rms_velocity", 0.1}, {"seed", c.seed}};
    if (o.quick) {
      const double Lx = box_width("small", 1.45e-4);
      v["Lx"] = Lx;
      v["Ly"] = 4 * Lx;
      v["Lz"] = Lx;
    }
    const Scene hc = make_scene(Preset::HomogeneousCooling, v);
    const ParticleInit init = initial_state(hc);
    for (const std::string variant : {"dry", "wet CLBV", "wet LT"})
      costs.push_back(time_engine("granular gas (dem bench scene)", variant,
                                  variant_settings(hc.dem_settings(), variant, wet_like), init, warmup, steps, repeats));
  }
  for (const auto& [label, out] : refs) {
    // The developed fluidized bed: the reference run's last state, DEM alone
    // (gravity off, as in the fluidized bench), the same positions for each kernel.
    DemSettings ds = out.result.scene.cfd_dem_settings().dem;
    ds.gravity = Vec3{};
    const ParticleSnapshot& f = out.result.final_state;
    const ParticleInit init{f.position, f.velocity, f.angular_velocity};
    const std::string where = "fluidized bed, end of the " + label + " reference run";
    std::vector<std::string> variants = {"dry"};
    if (label == "wet") variants = {"dry", "wet CLBV", "wet LT"};
    for (const std::string& variant : variants)
      costs.push_back(time_engine(where, variant, variant_settings(ds, variant, wet_like), init, warmup, steps, repeats));
  }
  for (const auto& v : costs)
    std::fprintf(stderr, "    %s, %s (%s): %.1f ns per particle-step, %.2f contacts, %.2f bridges per particle\n",
                 v.where.c_str(), v.variant.c_str(), v.kernel.c_str(), v.ns_per_particle_step, v.contacts_per_particle,
                 v.bridges_per_particle);

  const std::string probe_box = o.quick ? "small" : "study";
  std::vector<MemoryProbe> memory;
  for (const char* p : {"none", "binary-collision", "homogeneous-cooling", "fluidized"})
    memory.push_back(probe_memory(p, probe_box));
  for (const auto& m : memory)
    std::fprintf(stderr, "    memory %s: %lld particles, %lld gas cells, peak %.1f MiB\n", m.preset.c_str(),
                 static_cast<long long>(m.particles), static_cast<long long>(m.gas_cells), m.peak_mib);

  // Filtering: the dry scene on the 3.07 dp grid, off / at the default
  // filter_every / every gas step; best of two.
  std::vector<FilterCost> filter_costs;
  {
    SceneCase fc = cases.front();
    fc.t_end = o.quick ? 0.002 : 0.05;
    Setting st{"filter"};
    st.grid = 1;
    st.tc_over_dt = 100.0;
    st.substeps = 10;
    const Scene plain = scene_for(fc, st, 1.0, sample_interval, false);
    for (const std::string mode : {"off", "default", "every gas step"}) {
      std::map<std::string, SceneValue> v = plain.values;
      if (mode != "off") {
        v.erase("filter_cells");  // the default list (sizes that fit the grid)
        v["filter_every"] = mode == "default" ? 0.01 : plain.real("dt_g");
      }
      const Scene s = make_scene(plain.preset, v);
      FilterCost f;
      f.mode = mode + (mode == "off" ? " (filter_cells empty)"
                       : mode == "default" ? " (filter_every 0.01 s, k = " + s.text("filter_cells") + ")"
                                           : " (filter_every = dt_g, k = " + s.text("filter_cells") + ")");
      f.wall = 1e300;
      for (int r = 0; r < 2; ++r) {
        RunOptions ro;
        ro.threads = threads;
        const auto t0 = Clock::now();
        const double c0 = cpu_now();
        const RunResult res = run_scene(s, ro);
        f.wall = std::min(f.wall, cost_of(seconds_since(t0), cpu_now() - c0));
        f.gas_steps = static_cast<int64_t>(res.summary.number("gas_steps"));
        // Samples taken over the whole run: one per filter period (run_coupled.cpp).
        const int64_t period = std::max<int64_t>(1, std::llround(s.real("filter_every") / s.real("dt_g")));
        f.samples = mode == "off" ? 0 : f.gas_steps / period;
      }
      std::fprintf(stderr, "    filtering %s: %s %.2f s, %lld samples\n", f.mode.c_str(), cost_name(), f.wall,
                   static_cast<long long>(f.samples));
      filter_costs.push_back(f);
    }
  }

  // ---- files
  write_csv(base + ".csv", rows);
  std::filesystem::remove(partial_csv);

  std::ostringstream md;
  std::string command = "build/bin/wetbed-bench accuracy";
  for (const auto& a : args) command += " " + a;
  const Scene& s0 = cases.front().base;
  const double dp = s0.real("dp");
  md << "# Speed against error\n\n"
     << "Generated by `" << command << "` (" << utc_now() << "); do not edit by hand: rerun the command"
     << " (the CSV beside this file holds every number, the PNG the plot).\n\n"
     << "- Machine: " << machine_text(threads) << ". " << (o.jobs == 1 ? std::string("The runs are timed one after the other")
                                 : std::to_string(o.jobs) + " runs at a time (--jobs), one thread each") << "; 1-minute load "
     << "average " << load_start << " at the start, " << load_average()
     << " at the end (a load above the core count means the runs shared the cores with other work and their wall "
        "times are that much longer).\n"
     << "- Cost of a run: its " << cost_name()
     << (g_cost_is_cpu ? (o.jobs == 1 ? std::string(" (one thread: the process's CPU seconds")
                                        : std::string(" (one thread: the CPU seconds of the run's own thread")) +
                         ", what the wall time is on an idle core; it leaves out time the run waited for the core, "
                         "but not a core that runs slower: the project's two vCPUs have differed in speed by up to "
                         "1.6x for minutes, docs/performance.md, so costs carry noise of that order). Wall time is "
                         "shown too."
                       : " (several threads: CPU seconds would add the threads up).")
     << "\n"
     << "- Scene: " << (o.scene_file.empty() ? "the fluidized preset, phi " + fmt("%g", c.phi) : o.scene_file)
     << "; box " << fmt("%.4g", s0.real("Lx") / dp) << " x " << fmt("%.4g", s0.real("Ly") / dp) << " x "
     << fmt("%.4g", s0.real("Lz") / dp) << " dp (" << fmt("%.4g", s0.real("Lx") * 1e3) << " x "
     << fmt("%.4g", s0.real("Ly") * 1e3) << " x " << fmt("%.4g", s0.real("Lz") * 1e3) << " mm), "
     << rows.front().particles << " particles, Table 1 values otherwise; "
     << (o.scene_file.empty() ? "dry, and wet with Bo " + fmt("%g", c.Bo) + ", Lambda " + fmt("%g", c.Lambda) +
                                    " (CLBV, Mikami)"
                              : std::string(s0.wet() ? "wet" : "dry"))
     << ".\n";
  for (const auto& sc : cases)
    md << "- t_end (" << sc.label << "): " << fmt("%g", sc.t_end) << " s simulated per run, "
       << fmt("%g", kRefFactor * sc.t_end) << " s for the reference.\n";
  md << "- Time series sampled every " << fmt("%g", sample_interval * 1e3)
     << " ms; steady state, mean and SEM of slip / v_t as in every job (MSER-5 truncation, batch-means SEM, "
        "docs/analysis.md).\n"
     << "- Total wall time of the ladder: " << fmt("%.0f", ladder_wall) << " s (" << fmt("%.0f", ladder_cpu)
     << " s CPU).\n\n"
     << "The **reference** is the finest setting of every ladder at once: cells of "
     << fmt("%.3g", rows.front().cell_over_dp) << " dp (" << rows.front().n[0] << " x " << rows.front().n[1] << " x "
     << rows.front().n[2] << "), dt_p = t_c/100 (t_c = " << fmt("%.3g", collision_time(s0.material()))
     << " s, the dry binary collision time), 5 particle steps per gas step, microscopic drag (Beetstra). "
        "It runs " << fmt("%g", kRefFactor) << " x as long as the other rows, for the sem_tol rows; its mean, SEM "
        "(SEM_ref, the yardstick of every error) and Z are those of its first t_end, the window every other row "
        "has (a bed that still drifts would otherwise be compared over another span), when that window is steady, "
        "else its whole run's (said below the table); its time and cost columns are to t_end, its domain-limited "
        "mark is its whole run's. "
        "Every other row changes one setting of the reference. **Error** = steady mean slip / v_t minus the "
        "reference's; **sigma** = sqrt(SEM^2 + SEM_ref^2), the standard error of that difference if the runs are "
        "independent: an error within about 2 sigma is not distinguishable from noise at this run length. "
        "*within ref SEM*: **yes** when |error| <= SEM_ref and the row's own SEM is no larger than SEM_ref (it "
        "resolves differences that small); **no** when |error| - 2 sigma > SEM_ref (outside it beyond noise); "
        "**undecided** otherwise (the row's noise is too large to tell) and for rows that are not steady.\n\n";

  for (const auto& sc : cases) {
    const Row* ref = nullptr;
    for (const Row& r : rows)
      if (r.scene == sc.label && r.axis == "reference") ref = &r;
    md << "## " << (sc.label == "dry" ? "Dry" : "Wet") << " scene\n\n"
       << "| axis | setting | cells | dt_p / t_c | substeps | drag | t s | " << cost_name()
       << " s | wall s | x cheaper | slip / v_t ± SEM | steady | error ± sigma | error / sigma | within ref SEM |\n"
       << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const Row& r : rows) {
      if (r.scene != sc.label) continue;
      const std::string drag = r.correction == "none"           ? "none"
                               : r.correction == "dry-filtered" ? "H_dry"
                                                                : "H_wet (c_wet " + fmt("%.3g", r.c_wet) + ")";
      md << "| " << r.axis << " | " << r.name << (r.axis == "sem_tol" && !r.reached ? " (not reached: the whole reference run)" : "")
         << " | " << r.n[0] << "x" << r.n[1] << "x" << r.n[2] << " (" << fmt("%.3g", r.cell_over_dp) << " dp) | 1/"
         << fmt("%.0f", 1.0 / r.dt_p_over_tc) << " | " << r.substeps << " | " << drag << " | " << fmt("%.3g", r.axis == "reference" ? sc.t_end : r.t_simulated) << " | "
         << fmt("%.1f", r.cost) << " | " << fmt("%.1f", r.axis == "reference" ? cost_at(refs.at(sc.label).trace, sc.t_end).first : r.wall)
         << " | " << fmt("%.2f", r.speedup) << " | " << pm(r.mean, r.sem) << " | "
         << (r.steady ? "yes" : "**no**") << (r.domain_limited ? " (domain-limited)" : "") << " | "
         // An unsteady row has no SEM of its own: its sigma would be the reference's alone.
         << (r.axis == "reference" ? "0"
             : r.steady            ? fmt("%+.4f", r.error) + " ± " + fmt("%.4f", r.sigma)
                                   : fmt("%+.4f", r.error) + " (no SEM)")
         << " | " << (r.axis == "reference" ? "" : !r.steady || !(r.sigma > 0.0) ? "n/a" : fmt("%.1f", r.error / r.sigma))
         << " | "
         << (r.axis == "reference" ? "" : r.within == 1 ? "yes" : r.within == 0 ? "no" : "undecided") << " |\n";
    }
    md << "\n";
    if (ref) {
      const Outcome& o_ref = refs.at(sc.label);
      md << "Whole reference run (" << fmt("%g", ref->t_simulated) << " s simulated): " << fmt("%.1f", o_ref.cpu)
         << " s CPU, " << fmt("%.1f", o_ref.wall) << " s wall; slip / v_t " << pm(ref->ref_full_mean, ref->ref_full_sem)
         << " over its whole run; "
         << (ref->ref_window ? "the table's reference row is its first " + fmt("%g", sc.t_end) + " s, steady from " +
                                   fmt("%.3g", ref->steady_start) + " s"
                             : "its first " + fmt("%g", sc.t_end) +
                                   " s were not steady by the steady-state test, so the table's reference row "
                                   "holds its whole run's statistics (steady from " +
                                   fmt("%.3g", ref->steady_start) + " s)")
         << ".\n\n";
    }
    if (ref && !ref->steady)
      md << "**The reference run did not reach a steady state** (no steady window with a trustworthy SEM by its end): "
            "its errors are differences of window means, not of steady means; run longer (`--t-end`).\n\n";
    int unsteady = 0;
    for (const Row& r : rows)
      if (r.scene == sc.label && !r.steady) ++unsteady;
    if (unsteady > 0 && !(ref && !ref->steady))
      md << unsteady << " row(s) of this scene did not reach a steady state by t_end (marked **no**): their mean is "
         << "over the second half of the run and they have no SEM.\n\n";
    if (ref && ref->domain_limited)
      md << "In this box the wet agglomerates span the domain (domain-limited, as the study flags such scenes): the "
            "slip is the box's, not an unbounded bed's.\n\n";
  }
  md << "sem_tol rows are the reference run cut where a run with that `sem_tol` would have stopped (the solver checks "
        "at every sample; runs are deterministic, so the cut is exact), with the cost at that simulated time. "
        "Their tolerances are multiples of the whole reference run's SEM (8, 4, 2: halvings; 1.2: about what its "
        "end reaches), so that they cut at different times; wet rows may stop only from sem_min_time = "
     << fmt("%g", kWetSemMinTime) << " s (or t_end, if shorter)"
     << " on (docs/analysis.md: sem_tol alone can stop a wet run inside its agglomeration transient). "
        "Their errors are not independent of the reference (the same run), so sigma overstates the noise of the "
        "difference; they show what each halving of the tolerance costs. A tolerance never met runs to the "
        "reference's end (the whole run's mean and cost).\n\n"
     << "The coarse-grid rows use the 9.2 dp grid of the grid ladder; its uncorrected row is the grid ladder's last. "
     << "c_wet = " << fmt("%.3f", c_wet.value) << ": " << c_wet.note << ".\n\n"
     << "![cost against error](speed-vs-error.png)\n\n";

  // Cheaper settings that keep the error within the reference's SEM.
  md << "## Model only what a scene needs\n\n"
     << "### Cheaper settings within the reference's standard error\n\n";
  bool any = false;
  for (const auto& sc : cases) {
    std::vector<std::string> ok, bad, open;
    for (const Row& r : rows) {
      if (r.scene != sc.label || r.axis == "reference" || (r.axis == "sem_tol" && !r.reached)) continue;
      const std::string item = r.name + " (" + wetbed_bench::relative_cost(r.speedup) + ", error " + fmt("%+.4f", r.error) +
                               (r.steady ? "" : ", not steady") + ")";
      (r.within == 1 ? ok : r.within == 0 ? bad : open).push_back(item);
    }
    const Row* ref = nullptr;
    for (const Row& r : rows)
      if (r.scene == sc.label && r.axis == "reference") ref = &r;
    md << "- " << sc.label << " (reference SEM " << fmt("%.4f", ref ? ref->sem : 0.0) << "): ";
    if (ok.empty()) md << "none";
    for (size_t k = 0; k < ok.size(); ++k) md << (k ? "; " : "") << ok[k];
    md << ".\n  Outside it: ";
    if (bad.empty()) md << "none";
    for (size_t k = 0; k < bad.size(); ++k) md << (k ? "; " : "") << bad[k];
    md << ".\n  Undecided (noise too large, or not steady): ";
    if (open.empty()) md << "none";
    for (size_t k = 0; k < open.size(); ++k) md << (k ? "; " : "") << open[k];
    md << ".\n";
    any = true;
  }
  if (!any) md << "(no rows)\n";
  md << "\nAn undecided row needs a longer run to be told apart from the reference; a smaller SEM costs "
        "longer runs (see the sem_tol rows for what that costs).\n\n";

  md << "### Cost per particle-step: dry, wet CLBV, wet LT\n\n"
     << "DEM alone (the kernel each scene compiles: no bridge work when dry, no liquid bookkeeping without LT), "
     << steps << " steps after " << warmup << " warm-up steps, median of " << repeats << ", " << threads
     << " thread(s), " << cost_name() << ". Wet: Bo " << fmt("%g", c.Bo) << ", Lambda " << fmt("%g", c.Lambda)
     << ". The developed-bed rows restart the DEM from the reference run's final positions and velocities (gravity "
        "off, bridges re-form on contact during the warm-up; LT starts from Lambda of free liquid per particle).\n\n"
     << "| state | physics | kernel | particles | ns per particle-step | x dry (same state) | contacts / particle | "
        "bridges / particle |\n|---|---|---|---|---|---|---|---|\n";
  for (const auto& v : costs) {
    double dry = 0.0;
    for (const auto& w : costs)
      if (w.where == v.where && w.variant == "dry") dry = w.ns_per_particle_step;
    md << "| " << v.where << " | " << v.variant << " | " << v.kernel << " | " << v.particles << " | "
       << fmt("%.1f", v.ns_per_particle_step) << " | " << (dry > 0 ? fmt("%.2f", v.ns_per_particle_step / dry) : "")
       << " | " << fmt("%.2f", v.contacts_per_particle) << " | " << fmt("%.2f", v.bridges_per_particle) << " |\n";
  }
  md << "\nThe coupled reference runs themselves (" << cost_name()
     << " over particle-steps; the DEM's share from the run's own DEM / gas / coupling timers):\n\n";
  for (const auto& [label, out] : refs) {
    const Summary& s = out.result.summary;
    const double share = s.number("seconds_dem") / s.number("wall_seconds");
    const double per = 1e9 * cost_of(out.wall, out.cpu) / s.number("particle_steps");
    md << "- " << label << " (" << s.text_or("physics_variant", "?") << "): whole run " << fmt("%.1f", per)
       << " ns per particle-step, of which DEM " << fmt("%.0f", 100.0 * share) << " % (" << fmt("%.1f", share * per)
       << " ns), gas " << fmt("%.0f", 100.0 * s.number("seconds_gas") / s.number("wall_seconds")) << " %, coupling "
       << fmt("%.0f", 100.0 * s.number("seconds_coupling") / s.number("wall_seconds")) << " %.\n";
  }
  md << "\n"
     << "### DEM-only presets allocate no grid\n\n"
     << "Each preset run in a fresh process (`wetbed-bench accuracy --memory-probe PRESET`), " << probe_box
     << " box at phi 0.05; peak resident memory (VmHWM) of the whole process; *none* is the process without a scene. "
        "The DEM-only presets never construct the gas solver (`run_scene` dispatches them to the DEM loop; their "
        "summary has no `gas_cells`).\n\n"
     << "| preset | particles | gas cells | peak memory MiB | above the empty process MiB |\n|---|---|---|---|---|\n";
  for (const auto& m : memory)
    md << "| " << m.preset << " | " << m.particles << " | " << m.gas_cells << " | " << fmt("%.1f", m.peak_mib)
       << " | " << fmt("%.1f", m.peak_mib - memory.front().peak_mib) << " |\n";
  md << "\n### Filtering costs nothing unless asked\n\n"
     << "The dry scene on the " << fmt("%.3g", kCoarseOverDp / 3.0) << " dp grid, dt_p = t_c/100, 10 substeps, "
     << fmt("%g", o.quick ? 0.002 : 0.05)
     << " s, best of two. Off, the run loop tests one integer per gas step and touches no particle or cell for the "
        "analysis; on, each sample filters the fields for every k and bins every particle.\n\n"
     << "| filtered drag | samples | " << cost_name() << " s | extra s per sample |\n|---|---|---|---|\n";
  for (const auto& f : filter_costs) {
    const double extra = f.samples > 0 ? (f.wall - filter_costs.front().wall) / static_cast<double>(f.samples) : 0.0;
    md << "| " << f.mode << " | " << f.samples << " | " << fmt("%.2f", f.wall) << " | "
       << (f.samples > 0 ? fmt("%.2g", extra) : "") << " |\n";
  }
  md << "\n## How to regenerate\n\n```sh\ncmake --build build --target wetbed-bench\n"
     << (o.quick ? "" : "nice -n 10 ") << command << "\n```\n\n"
     << "Options: `--box small|medium|study` (18.4, 36.8 dp wide or the study's 0.008 m; 4 x as tall), `--t-end S`, "
        "`--threads T`, `--scene FILE` (one gas scene instead of the two references), `--c-wet C`, `--out DIR`, "
        "`--quick` (a few ms per run: a smoke test of the machinery, the numbers mean nothing).\n";
  {
    std::ofstream f(base + ".md");
    f << md.str();
    if (!f) throw SolverError("cannot write " + base + ".md");
  }
  // The plot last: a gnuplot failure leaves the table and the CSV in place.
  write_plot(base + ".png", rows,
             o.scene_file.empty() ? "wet, Bo " + fmt("%g", c.Bo) + ", Lambda " + fmt("%g", c.Lambda) : "wet");
  std::fprintf(stderr, "[accuracy] wrote %s.md, .csv, .png (%.0f s in all)\n", base.c_str(), seconds_since(t_start));
  return 0;
}

}  // namespace wetbed_bench

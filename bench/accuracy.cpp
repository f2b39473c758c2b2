// wetbed-bench accuracy: speed against error (issues 6 and 24).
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
//   sem_tol   8, 4, 2 and 1.2 times the SEM of a whole reference run (wet
//             rows stop no earlier than sem_min_time 0.5 s).
// The reference is the finest setting of every ladder at once (2.04 dp cells,
// t_c / 100, 5 sub-steps, no correction).
//
// Common starting states and replicates (issue 24): the reference runs from
// rest to the branch point (--branch-at, after the start-up transient: the
// spin-up), and EVERY row, the reference's own included, runs R replicates
// (--replicates, default 4) from that developed bed, each with its own
// branch_seed (replicate 0 the plain branch, r > 0 a kick of 1e-6 v_t:
// docs/model.md, "Replicates of a branch"), for t_end of simulated time. A
// replicate's value is its mean slip / v_t over its window (branch point +
// --settle, end]: the settle drops the bed's adjustment to the row's new
// numerics. A row's mean is the mean of its replicates' values and its
// standard error their spread over sqrt(R): independent runs, not batch
// means of one autocorrelated run. Error = row mean - reference mean, sigma =
// sqrt(SE^2 + SE_ref^2), and the verdict (ladder_stats.hpp) uses the
// Student t factor of the Welch degrees of freedom of that difference.
//
// sem_tol rows are not separate runs: a run with sem_tol stops at the first
// time-series sample where the steady-state analysis of the samples so far is
// steady, not drifting, with SEM < sem_tol (run_coupled.cpp). Every reference
// replicate is a run from rest (the spin-up, then its branch), so each is cut
// where such a run would have stopped, with the cost at that time (the
// spin-up's cost, linear in simulated time, plus the replicate's); the row
// combines the replicates' cuts. Cuts that all fall inside the spin-up are one
// run, not R: such a row has that run's batch-means SEM and no verdict.
//
// Cost: with one thread, the CPU time of the run's own thread (what its wall
// time is on an idle core: the project's two cores are shared, and a nice'd
// run's wall time grows with whatever else runs); with more threads, or runs
// on the service (--server: each run's wall time as its worker measured it),
// the wall time. A row's cost is the mean over its replicates.
//
// c_wet (H_wet = c_wet H_dry) is, as in the study, taken from the wet filtered
// drag: both spin-ups sample the filtered drag for the one filter of odd k
// cells closest to 9.2 dp, and c_wet is the wet over the dry beta /
// beta_micro, per filtered-phi bin, averaged with the wet counts as weights
// over the bins both runs populate (--c-wet C fixes it instead).
//
// The ladder runs switch off what they do not measure: filtered drag sampling
// (except in the spin-ups, for c_wet) and snapshots; agglomerate sampling
// (wet, every v_t/g) stays, as in any job. The time series is sampled every
// 1 ms of simulated time (every 0.1 ms with --quick), rounded to whole gas
// steps, the same for every setting.
//
// --server ADDR runs the same runs as sweeps of the service (the spin-ups,
// then one sweep per scene with start_from = its spin-up job and replicates
// = R), waits for them, downloads the results and writes the same report;
// the sweep files are written next to it (ladder_service.hpp).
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
#include <vector>

#include "bench_common.hpp"
#include "ladder_service.hpp"
#include "ladder_stats.hpp"
#include "wetbed/io/result_file.hpp"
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

struct Setting {
  std::string axis;  // reference, grid, dt_p, substeps, correction, sem_tol
  int grid = 0;      // index into kCellDivisors
  double tc_over_dt = 100.0;
  int substeps = 5;
  std::string correction = "none";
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
  double t_end = 0.0;     // s simulated by every ladder run after the branch point
  double t_branch = 0.0;  // s: the spin-up from rest, the developed bed every run branches from
  double settle = 0.0;    // s after the branch point left out of a replicate's window
  double window_from() const { return t_branch + settle; }
  double run_end() const { return t_branch + t_end; }
};

struct Row {
  int number = 0;  // the row's marker in the plot and its first table column
  std::string scene, axis, name;
  double cell_over_dp = 0.0;
  int64_t n[3] = {0, 0, 0};
  double dt_p_over_tc = 0.0;
  int substeps = 0;
  std::string correction;
  double c_wet = 1.0;
  double sem_tol = 0.0;
  int reached = 1;  // sem_tol rows: 1 when every replicate met the tolerance before its end
  // t_simulated: per run after the branch point (sem_tol rows: the mean cut
  // time from t = 0); wall, cpu, cost: the mean over the replicates of one
  // run's (sem_tol rows: to the cut, spin-up included).
  double t_simulated = 0.0, wall = 0.0, cpu = 0.0, cost = 0.0, speedup = 1.0;
  int64_t particles = 0, particle_steps = 0;
  // mean: of the replicates' window means; sd: their spread; sem: sd /
  // sqrt(replicates) (a one-run sem_tol row: that run's batch-means SEM).
  double mean = 0.0, sem = 0.0, std = 0.0;
  int replicates = 0;
  int one_run = 0;  // sem_tol rows whose cuts all fall inside the shared spin-up
  int steady = 0;   // 1: the row has a standard error (two or more replicates, or one run's steady SEM)
  double steady_start = 0.0;  // s: the window's start (branch point + settle; sem_tol rows: the mean MSER start)
  int domain_limited = 0;
  double Z = 0.0;
  double error = 0.0, sigma = 0.0, t_factor = 0.0, dof = 0.0;
  // 1 within, 0 outside beyond noise, -1 undecided (ladder_stats.hpp, judge_row).
  int within = -1;
  double sem_min_time = 0.0;  // sem_tol rows: the wait before a cut
  double seconds_dem = 0.0;
};

struct Options {
  bool quick = false;
  std::string scene_file, out = "docs", box = "small";
  std::optional<double> t_end, c_wet, branch_at, settle;
  int jobs = 1;        // ladder runs at once (each with one thread)
  int replicates = 4;  // runs of every setting from the reference's developed bed
  std::string server, client, token_file;  // --server: the runs as sweeps of the service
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
// sampling, correction, analysis and run keys replaced; t_end is the run's
// end (from t = 0), branch_seed its replicate's (0: no kick).
Scene scene_for(const SceneCase& sc, const Setting& st, double c_wet, double sample_interval, bool filter,
                double t_end, int64_t branch_seed) {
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
  v["t_end"] = t_end;
  v["sem_tol"] = 0.0;
  v["drag_correction"] = st.correction;
  v["c_wet"] = c_wet;
  v["snapshot_every"] = 0.0;
  v["filter_cells"] = std::string("");
  v["branch_seed"] = branch_seed;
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

// One run of the ladder: a scene's spin-up from rest (setting -1), or
// replicate r of setting s, branched from the end of that spin-up.
struct LadderRun {
  size_t scene = 0;
  int setting = -1;
  int replicate = 0;
  bool started = false, done = false;
  std::optional<Scene> scene_run;
  RunResult result;
  double wall = 0.0, cpu = 0.0;  // this run's own, s
};

struct RunTiming {
  double wall = 0.0, cpu = 0.0;
};

RunTiming run_one(const Scene& scene, int threads, const std::string& what, RunOptions opt, RunResult& out) {
  // One OpenMP thread runs on the calling thread, so its CPU time is the run's.
  const auto cpu = threads == 1 ? thread_cpu_now : cpu_now;
  const double cpu0 = cpu();
  const auto wall0 = Clock::now();
  opt.threads = threads;
  opt.progress_interval_s = 0.5;
  auto last_print = Clock::now();
  opt.progress = [&](const Progress& p) {
    if (seconds_since(last_print) >= 30.0) {
      last_print = Clock::now();
      std::fprintf(stderr, "    %s: t %.4g / %.4g s, wall %.0f s, slip/v_t %.4f\n", what.c_str(), p.time, p.t_end,
                   p.wall_seconds, p.slip_over_vt);
    }
  };
  out = run_scene(scene, opt);
  return {seconds_since(wall0), cpu() - cpu0};
}

// ---------------------------------------------------------------- rows

std::string setting_name(const Setting& st, double cell_over_dp) {
  std::ostringstream n;
  if (st.axis == "reference") n << "reference";
  else if (st.axis == "grid") n << "cell " << fmt("%.3g", cell_over_dp) << " dp";
  else if (st.axis == "dt_p") n << "dt_p t_c/" << fmt("%g", st.tc_over_dt);
  else if (st.axis == "substeps") n << st.substeps << " substeps";
  else if (st.axis == "correction") n << "9.2 dp + " << (st.correction == "dry-filtered" ? "H_dry" : "H_wet");
  return n.str();
}

// A setting's row from its replicates (all finished).
Row row_from(const SceneCase& sc, const Setting& st, const std::vector<const LadderRun*>& reps) {
  const LadderRun& first = *reps.front();
  const Scene& scene = *first.scene_run;
  const Summary& s = first.result.summary;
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
  r.t_simulated = sc.t_end;
  r.particles = static_cast<int64_t>(s.number("particles"));
  r.particle_steps = r.particles * std::llround(sc.t_end / scene.real("dt_p"));
  r.steady_start = sc.window_from();
  r.name = setting_name(st, r.cell_over_dp);
  std::vector<double> means;
  double z = 0.0;
  for (const LadderRun* run : reps) {
    const TimeSeries& ts = run->result.timeseries;
    const WindowMean w = window_mean(ts.time, ts.slip_over_vt, ts.bridges, r.particles, sc.window_from(), sc.run_end());
    if (w.samples == 0) continue;
    means.push_back(w.mean);
    z += w.Z;
    r.wall += run->wall;
    r.cpu += run->cpu;
    r.seconds_dem += run->result.summary.number("seconds_dem");
    r.domain_limited |= static_cast<int>(run->result.summary.number("domain_limited"));
  }
  const Replicated rep = combine_replicates(means);
  const double n = std::max(1, rep.n);
  r.replicates = rep.n;
  r.mean = rep.mean;
  r.std = rep.sd;
  r.sem = rep.se;
  r.steady = rep.n >= 2 ? 1 : 0;
  r.Z = z / n;
  r.wall /= n;
  r.cpu /= n;
  r.seconds_dem /= n;
  r.cost = cost_of(r.wall, r.cpu);
  return r;
}

Replicated replicated_of(const Row& r) {
  Replicated q;
  q.n = r.one_run ? 1 : r.replicates;
  q.mean = r.mean;
  q.sd = r.std;
  q.se = r.sem;
  return q;
}

// A row's error against its scene's reference (ladder_stats.hpp).
void set_error(Row& r, const Row& ref) {
  r.speedup = ref.cost / r.cost;
  if (r.axis == "reference") {  // the zero of the errors
    r.error = 0.0;
    r.sigma = r.t_factor = r.dof = 0.0;
    r.within = 1;
    return;
  }
  const Verdict v = judge_row(replicated_of(r), replicated_of(ref));
  r.error = v.error;
  r.sigma = v.sigma;
  r.t_factor = v.t;
  r.dof = v.dof;
  r.within = v.within;
  // One run (a sem_tol row cut inside the spin-up): its batch-means SEM
  // gives a sigma to show, but one run is no spread of replicates: no verdict.
  if (r.one_run && r.steady && std::isfinite(ref.sem)) r.sigma = std::hypot(r.sem, ref.sem);
}

double mean_Z(const TimeSeries& ts, size_t first, size_t last, int64_t particles) {
  if (last < first || last >= ts.size()) return 0.0;
  double z = 0.0;
  for (size_t j = first; j <= last; ++j) z += 2.0 * static_cast<double>(ts.bridges[j]);
  return z / (static_cast<double>(last - first + 1) * static_cast<double>(std::max<int64_t>(1, particles)));
}

// Where a run with sem_tol `tol` (from sem_min_time `min_time` on) stops in
// this series: the sample index, or none.
struct Cut {
  bool reached = false;
  size_t index = 0;
  SteadyStats stats;
};

std::vector<Cut> sem_tol_cuts(const TimeSeries& ts, const std::vector<double>& tol, double min_time) {
  std::vector<Cut> cuts(tol.size());
  std::vector<double> t, x;
  for (size_t i = 0; i < ts.size(); ++i) {
    t.push_back(ts.time[i]);
    x.push_back(ts.slip_over_vt[i]);
    bool open = false;
    for (const auto& c : cuts) open |= !c.reached;
    if (!open) break;
    if (i + 1 < 2 || ts.time[i] < min_time) continue;
    const SteadyStats st = analyse_steady_state(t, x);
    if (!st.steady || st.drifting) continue;
    for (size_t k = 0; k < tol.size(); ++k)
      if (!cuts[k].reached && st.sem < tol[k]) cuts[k] = {true, i, st};
  }
  return cuts;
}

// The sem_tol rows from the reference's replicates (see the file comment):
// the tolerances are multiples of the SEM of reference replicate 0's whole
// run from rest, and a wet row may stop only from min_time on.
std::vector<Row> sem_tol_rows(const SceneCase& sc, const Row& ref, const LadderRun& spin,
                              const std::vector<const LadderRun*>& reps, double min_time) {
  const size_t levels = std::size(kSemTolFactors);
  // Each replicate's whole run, analysed once: replicate 0's sets the
  // tolerances, and a tolerance a replicate never meets takes its whole run.
  std::vector<SteadyStats> whole;
  for (const LadderRun* rep : reps) whole.push_back(analyse_steady_state(rep->result.timeseries.time,
                                                                         rep->result.timeseries.slip_over_vt));
  const double sem_run = whole.front().steady ? whole.front().sem : ref.sem;
  std::vector<double> tol(levels);
  for (size_t k = 0; k < levels; ++k) tol[k] = kSemTolFactors[k] * sem_run;
  const double spin_cost = cost_of(spin.wall, spin.cpu);
  const auto cost_at = [&](const LadderRun& rep, double t) {
    // The spin-up's cost and the branch's, each linear in simulated time.
    if (t <= sc.t_branch) return spin_cost * t / std::max(sc.t_branch, 1e-300);
    return spin_cost + cost_of(rep.wall, rep.cpu) * (t - sc.t_branch) / std::max(sc.t_end, 1e-300);
  };
  std::vector<std::vector<Cut>> cuts;
  for (const LadderRun* rep : reps) cuts.push_back(sem_tol_cuts(rep->result.timeseries, tol, min_time));
  std::vector<Row> rows;
  for (size_t k = 0; k < levels; ++k) {
    Row r = ref;
    r.axis = "sem_tol";
    r.sem_tol = tol[k];
    r.sem_min_time = min_time;
    r.name = "sem_tol " + fmt("%.3g", tol[k]) + " (" + fmt("%g", kSemTolFactors[k]) + " SEM_run)";
    r.reached = 1;
    std::vector<double> means;
    double t_sum = 0.0, cost_sum = 0.0, z_sum = 0.0, start_sum = 0.0;
    bool all_in_spin_up = true;
    for (size_t q = 0; q < reps.size(); ++q) {
      const Cut& c = cuts[q][k];
      const TimeSeries& ts = reps[q]->result.timeseries;
      // Never met: such a run goes on to its end (the replicate's whole run).
      const SteadyStats& st = c.reached ? c.stats : whole[q];
      const size_t last = c.reached ? c.index : ts.size() - 1;
      const double t = ts.time[last];
      r.reached &= c.reached ? 1 : 0;
      all_in_spin_up &= t <= sc.t_branch * (1.0 + 1e-9);
      means.push_back(st.mean);
      t_sum += t;
      cost_sum += cost_at(*reps[q], t);
      z_sum += mean_Z(ts, st.start_index, last, ref.particles);
      start_sum += st.start_time;
      if (q == 0) {
        r.sem = st.steady ? st.sem : NAN;
        r.steady = st.steady ? 1 : 0;
      }
    }
    const double n = static_cast<double>(reps.size());
    r.t_simulated = t_sum / n;
    r.cost = cost_sum / n;
    r.wall = r.cpu = r.cost;  // to the cut, estimated from the runs' costs (see cost_at)
    r.Z = z_sum / n;
    r.steady_start = start_sum / n;
    r.particle_steps = static_cast<int64_t>(std::llround(static_cast<double>(ref.particles) * r.t_simulated /
                                                         spin.scene_run->real("dt_p")));
    r.one_run = all_in_spin_up ? 1 : 0;
    if (all_in_spin_up) {
      // The same samples in every replicate: one run, with its batch-means SEM.
      r.replicates = 1;
      r.mean = means.front();
      r.std = NAN;
    } else {
      const Replicated rep = combine_replicates(means);
      r.replicates = rep.n;
      r.mean = rep.mean;
      r.std = rep.sd;
      r.sem = rep.se;
      r.steady = rep.n >= 2 ? 1 : 0;
    }
    rows.push_back(r);
  }
  return rows;
}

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
       "steady,steady_start_s,domain_limited,Z_mean,error,error_sigma,within_ref_sem,sem_min_time_s,number,replicates,"
       "one_run,t_factor,dof\n";
  // Empty fields: no standard error (sem, std, error_sigma) or no t factor.
  const auto opt = [](double x) { return std::isfinite(x) ? fmt("%.6g", x) : std::string(); };
  char b[1024];
  for (const Row& r : rows) {
    std::snprintf(b, sizeof b,
                  "%s,%s,%s,%.6g,%lld,%lld,%lld,%.6g,%d,%s,%.6g,%.6g,%d,%.6g,%.6g,%.6g,%.6g,%.6g,%lld,%lld,%.8g,%s,%s,%d,"
                  "%.6g,%d,%.6g,%.6g,%s,%d,%g,%d,%d,%d,%s,%s\n",
                  r.scene.c_str(), r.axis.c_str(), r.name.c_str(), r.cell_over_dp, static_cast<long long>(r.n[0]),
                  static_cast<long long>(r.n[1]), static_cast<long long>(r.n[2]), r.dt_p_over_tc, r.substeps,
                  r.correction.c_str(), r.c_wet, r.sem_tol, r.reached, r.t_simulated, r.wall, r.cpu, r.cost, r.speedup,
                  static_cast<long long>(r.particles), static_cast<long long>(r.particle_steps), r.mean,
                  opt(r.sem).c_str(), opt(r.std).c_str(), r.steady, r.steady_start, r.domain_limited, r.Z, r.error,
                  opt(r.sigma).c_str(), r.within, r.sem_min_time, r.number, r.replicates, r.one_run,
                  opt(r.t_factor).c_str(), opt(r.dof).c_str());
    f << b;
  }
  if (!f) throw SolverError("cannot write " + path);
}

// One panel per scene, cost against error; each point is numbered with its
// row of the report's tables (the labels stay short, so they do not
// overlap), bars t sigma (the 95 % interval of the difference), the axes
// fitted to the points.
void write_plot(const std::string& path, const std::vector<Row>& rows, const std::string& wet_title) {
  const std::string script_path = path + ".gp.tmp";
  std::vector<std::string> scenes;
  for (const Row& r : rows)
    if (std::find(scenes.begin(), scenes.end(), r.scene) == scenes.end()) scenes.push_back(r.scene);
  {
    std::ofstream g(script_path);
    g << "set terminal pngcairo size " << (scenes.size() > 1 ? 1500 : 800) << ",700 font ',10'\n"
      << "set output '" << path << "'\n"
      << "set xlabel '" << cost_name() << " of a run, s (log)'\n"
      << "set ylabel 'error in slip / v_t against the reference'\n"
      << "set termoption noenhanced\nset logscale x\nset grid\nset key top left box opaque\nset xzeroaxis lt -1\n"
      << "set autoscale fix\nset offsets graph 0.08, graph 0.08, graph 0.1, graph 0.1\n";
    // Log-axis tics at 1, 2, 5 x 10^k over the costs (gnuplot labels only
    // powers of ten, and a ladder's costs often lie between two).
    double lo = 1e300, hi = 0.0;
    for (const Row& r : rows)
      if (r.cost > 0.0) {
        lo = std::min(lo, r.cost);
        hi = std::max(hi, r.cost);
      }
    if (hi > 0.0) {
      std::string tics;
      for (int e = static_cast<int>(std::floor(std::log10(lo))) - 1; e <= static_cast<int>(std::ceil(std::log10(hi))); ++e)
        for (double m : {1.0, 2.0, 5.0}) {
          const double v = m * std::pow(10.0, e);
          tics += (tics.empty() ? "" : ", ") + std::string("'") + fmt("%g", v) + "' " + fmt("%g", v);
        }
      g << "set xtics (" << tics << ")\n";
    }
    // Inline data blocks; an empty one is left out of the plot (gnuplot 5.4
    // crashes on a labels plot of no points). Rows at the same point (sem_tol
    // cuts at the same sample) share one label, "11-14".
    std::map<std::string, int> points;
    for (const std::string& scene : scenes)
      for (const bool cuts : {false, true}) {
        const std::string name = scene + (cuts ? "_sem" : "");
        int& n = points[name];
        g << "$" << name << " << EOD\n";
        std::vector<const Row*> group;
        const auto flush = [&]() {
          if (group.empty()) return;
          const Row& r = *group.front();
          const double bar =
              std::isfinite(r.sigma) ? (std::isfinite(r.t_factor) && r.t_factor > 0 ? r.t_factor : 2.0) * r.sigma : 0.0;
          const std::string label = group.size() == 1 ? std::to_string(r.number)
                                                      : std::to_string(r.number) + "-" + std::to_string(group.back()->number);
          g << r.cost << " " << r.error << " " << bar << " \"" << label << "\"\n";
          ++n;
          group.clear();
        };
        for (const Row& r : rows)
          if (r.scene == scene && (cuts ? r.axis == "sem_tol" : r.axis != "sem_tol")) {
            if (!group.empty() && (group.front()->cost != r.cost || group.front()->error != r.error)) flush();
            group.push_back(&r);
          }
        flush();
        g << "EOD\n";
      }
    g << "set multiplot layout 1," << scenes.size()
      << " title \"Speed against error: mean slip / v_t minus the reference\\nbars: 95 % interval of the difference; "
         "numbers: the rows of speed-vs-error.md\"\n";
    for (const std::string& scene : scenes) {
      const std::string colour = scene == "dry" ? "#1f77b4" : "#d62728";
      std::vector<std::string> parts;
      if (points[scene] > 0) {
        parts.push_back("$" + scene + " using 1:2:3 with yerrorbars pt 7 ps 1.2 lc rgb '" + colour +
                        "' title 'ladder rows (replicated)'");
        parts.push_back("$" + scene + " using 1:2:(stringcolumn(4)) with labels left offset 0.8,0.6 font ',9' tc rgb '" +
                        colour + "' notitle");
      }
      if (points[scene + "_sem"] > 0) {
        parts.push_back("$" + scene + "_sem using 1:2:3 with yerrorbars pt 6 ps 1.2 lc rgb '#555555' title 'sem_tol cuts'");
        parts.push_back("$" + scene +
                        "_sem using 1:2:(stringcolumn(4)) with labels left offset 0.8,-0.6 font ',9' tc rgb '#555555' "
                        "notitle");
      }
      g << "set title '" << (scene == "wet" ? wet_title : scene) << "'\n";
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

std::string pm(double mean, double sem) {
  return fmt("%.4f", mean) + " ± " + (std::isfinite(sem) ? fmt("%.4f", sem) : std::string("n/a"));
}

}  // namespace

int bench_accuracy(const std::vector<std::string>& args) {
  CommonArgs c;
  c.Bo = 10.0;
  c.Lambda = 0.0061;
  c.steps = -1;
  Options o;
  BenchArgs cli("accuracy");
  cli.add_common(c);
  for (const char* v : {"--scene", "--out", "--box", "--t-end", "--c-wet", "--jobs", "--memory-probe", "--replicates",
                        "--branch-at", "--settle", "--server", "--client", "--token-file"})
    cli.value(v);
  cli.flag("--quick");
  if (!cli.parse(args)) return 0;
  if (cli.given("--scene")) o.scene_file = cli.text("--scene");
  o.quick = cli.given("--quick");
  if (cli.given("--out")) o.out = cli.text("--out");
  if (cli.given("--box")) o.box = cli.text("--box");
  if (cli.given("--t-end")) o.t_end = cli.number("--t-end");
  if (cli.given("--c-wet")) o.c_wet = cli.number("--c-wet");
  if (cli.given("--jobs")) o.jobs = static_cast<int>(cli.whole("--jobs", 1, 64));
  o.replicates = o.quick ? 2 : 4;
  if (cli.given("--replicates")) o.replicates = static_cast<int>(cli.whole("--replicates", 1, 64));
  if (cli.given("--branch-at")) o.branch_at = cli.number("--branch-at");
  if (cli.given("--settle")) o.settle = cli.number("--settle");
  if (cli.given("--server")) o.server = cli.text("--server");
  if (cli.given("--client")) o.client = cli.text("--client");
  if (cli.given("--token-file")) o.token_file = cli.text("--token-file");
  if (cli.given("--memory-probe")) o.memory_probe = cli.text("--memory-probe");
  if (!o.memory_probe.empty()) return memory_probe_main(o);
  const bool on_service = !o.server.empty();
  if (!on_service && (cli.given("--client") || cli.given("--token-file")))
    throw wetbed::cli::UsageError("accuracy: --client and --token-file go with --server ADDR (the runs as sweeps of the service)");
  if (on_service && cli.given("--jobs"))
    throw wetbed::cli::UsageError("accuracy: --jobs is for local runs; with --server the service's workers run the ladder");
  const int threads = c.threads > 0 ? c.threads : omp_get_max_threads();
  // On the service each run's cost is its worker's wall time.
  g_cost_is_cpu = threads == 1 && !on_service;
  if (o.jobs > 1 && threads != 1)
    throw SceneError("--jobs " + std::to_string(o.jobs) + " needs --threads 1 (each run then has one thread and "
                     "its CPU time is its cost); got --threads " + std::to_string(threads));
  for (const auto& [flag, value] : {std::pair<const char*, std::optional<double>>{"--t-end", o.t_end},
                                    {"--branch-at", o.branch_at}})
    if (value && !(*value > 0.0 && *value <= 100.0))
      throw wetbed::cli::UsageError("accuracy: " + std::string(flag) + " " + fmt("%g", *value) +
                       ": expected simulated seconds above 0, at most 100");
  if (o.settle && !(*o.settle >= 0.0 && *o.settle <= 100.0))
    throw wetbed::cli::UsageError("accuracy: --settle " + fmt("%g", *o.settle) + ": expected simulated seconds from 0 to 100");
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
  // Spin-up, span and settle per scene (small box, measured on trial runs):
  // the dry slip settles within ~0.1 s of rest and decorrelates over ~13 ms;
  // the wet bed agglomerates over ~0.08 s and its slip settles by ~0.3 s. A
  // replicate's kick of 1e-6 v_t has grown to independence after ~40 ms
  // (docs/model.md, "Replicates of a branch"), and a changed grid or time
  // step re-adjusts the gas within a few ms: a settle of 0.1 s leaves a
  // window of 0.25 s (dry, ~19 correlation times) and 0.2 s (wet).
  const auto with_times = [&](SceneCase sc, double t_branch, double span, double settle) {
    sc.t_branch = o.branch_at.value_or(o.quick ? 0.002 : t_branch);
    sc.t_end = o.t_end.value_or(o.quick ? 0.002 : span);
    sc.settle = o.settle.value_or(o.quick ? 0.0005 : settle);
    if (!(sc.settle < sc.t_end))
      throw wetbed::cli::UsageError("accuracy: --settle " + fmt("%g", sc.settle) + " s leaves no window in a run of --t-end " +
                       fmt("%g", sc.t_end) + " s (" + sc.label + " scene)");
    return sc;
  };
  if (!o.scene_file.empty()) {
    Scene s = load_scene_file(o.scene_file);
    if (!has_gas(s.preset)) throw SceneError(o.scene_file + ": the accuracy ladder needs a gas preset (fluidized)");
    cases.push_back(with_times({s.wet() ? "wet" : "dry", s}, 0.3, s.real("t_end"), 0.1));
  } else {
    const double dp = 1.45e-4;
    const double Lx = box_width(o.box, dp);
    std::map<std::string, SceneValue> v = {{"phi", c.phi},     {"seed", c.seed},           {"Lx", Lx},
                                           {"Ly", 4.0 * Lx},   {"Lz", Lx},                 {"Nx", int64_t{2}},
                                           {"Ny", int64_t{8}}, {"Nz", int64_t{2}}};
    cases.push_back(with_times({"dry", make_scene(Preset::Fluidized, v)}, 0.3, 0.35, 0.1));
    v["Bo"] = c.Bo;
    v["Lambda"] = c.Lambda;
    cases.push_back(with_times({"wet", make_scene(Preset::Fluidized, v)}, 0.4, 0.3, 0.1));
  }
  std::vector<std::vector<Setting>> settings;
  for (const auto& sc : cases) settings.push_back(ladder(sc.base.wet()));

  // ---- the runs: per scene its spin-up, then R replicates of every setting
  std::vector<LadderRun> runs;
  for (size_t k = 0; k < cases.size(); ++k) {
    LadderRun spin;
    spin.scene = k;
    runs.push_back(spin);
  }
  // Replicate-major, so that every setting has a first replicate early.
  for (int r = 0; r < o.replicates; ++r)
    for (size_t k = cases.size(); k-- > 0;)
      for (size_t s = 0; s < settings[k].size(); ++s) {
        LadderRun run;
        run.scene = k;
        run.setting = static_cast<int>(s);
        run.replicate = r;
        runs.push_back(run);
      }
  const auto spin_of = [&](size_t scene) -> LadderRun& { return runs[scene]; };
  const auto replicates_of = [&](size_t scene, size_t setting) {
    std::vector<const LadderRun*> out;
    for (const LadderRun& run : runs)
      if (run.scene == scene && run.setting == static_cast<int>(setting)) out.push_back(&run);
    std::sort(out.begin(), out.end(), [](const LadderRun* a, const LadderRun* b) { return a->replicate < b->replicate; });
    return out;
  };
  CWet c_wet;
  if (o.c_wet) {
    c_wet.value = *o.c_wet;
    c_wet.note = "given with --c-wet";
  } else if (cases.size() < 2) {
    c_wet.note = "one scene only (--scene), no dry spin-up to compare with; c_wet = 1 (give --c-wet)";
  }
  const bool filter_spin_ups = !o.c_wet && cases.size() == 2;
  const auto spin_up_scene = [&](size_t k) {
    return scene_for(cases[k], settings[k].front(), 1.0, sample_interval, filter_spin_ups, cases[k].t_branch, 0);
  };
  const auto replicate_scene = [&](const LadderRun& run) {
    const SceneCase& sc = cases[run.scene];
    const Setting& st = settings[run.scene][static_cast<size_t>(run.setting)];
    return scene_for(sc, st, st.correction == "wet-filtered" ? c_wet.value : 1.0, sample_interval, false, sc.run_end(),
                     replicate_seed(0, run.replicate));
  };
  const auto needs_c_wet = [&](const LadderRun& run) {
    return run.setting >= 0 && settings[run.scene][static_cast<size_t>(run.setting)].correction == "wet-filtered" &&
           filter_spin_ups;
  };
  const auto describe_run = [&](const LadderRun& run) {
    const SceneCase& sc = cases[run.scene];
    if (run.setting < 0) return sc.label + " spin-up";
    return sc.label + " " + setting_name(settings[run.scene][static_cast<size_t>(run.setting)],
                                         run.scene_run ? run.scene_run->real("Lx") /
                                                             static_cast<double>(run.scene_run->integer("Nx")) /
                                                             sc.base.real("dp")
                                                       : 0.0) +
           " #" + std::to_string(run.replicate);
  };
  const std::string base = (std::filesystem::path(o.out) / "speed-vs-error").string();
  std::string sweeps_text;  // the sweeps submitted (--server), for the report
  if (!on_service) {
    // Local: --jobs runs at once, each in its own thread with one OpenMP
    // thread; results do not depend on --jobs (each run is deterministic),
    // only the wall time does. Spin-ups first (the wet one, the longest,
    // before the dry one); a replicate waits for its scene's spin-up, the
    // H_wet rows for both (c_wet comes from their filtered drag).
    const std::filesystem::path work = std::filesystem::path(o.out) / ".speed-vs-error-work";
    std::filesystem::remove_all(work);
    std::filesystem::create_directories(work);
    const auto checkpoint_of = [&](size_t k) { return (work / ("spin-up-" + cases[k].label + ".h5")).string(); };
    std::vector<size_t> queue;
    for (size_t k = cases.size(); k-- > 0;) queue.push_back(k);
    for (size_t i = cases.size(); i < runs.size(); ++i) queue.push_back(i);
    std::mutex mutex;
    std::condition_variable changed;
    size_t started = 0, finished = 0;
    std::exception_ptr failure;
    const auto ready = [&](const LadderRun& run) {
      if (run.setting < 0) return true;
      if (!spin_of(run.scene).done) return false;
      if (needs_c_wet(run))
        for (size_t k = 0; k < cases.size(); ++k)
          if (!spin_of(k).done) return false;
      return true;
    };
    const auto worker = [&]() {
      std::unique_lock<std::mutex> lock(mutex);
      for (;;) {
        if (failure || started == runs.size()) return;
        LadderRun* pick = nullptr;
        for (size_t i : queue)
          if (!runs[i].started && ready(runs[i])) {
            pick = &runs[i];
            break;
          }
        if (!pick) {
          changed.wait(lock);
          continue;
        }
        LadderRun& run = *pick;
        run.started = true;
        ++started;
        RunOptions opt;
        try {
          if (needs_c_wet(run) && !c_wet.measured && c_wet.note.empty())
            c_wet = measure_c_wet(spin_of(0).result, spin_of(1).result);
          run.scene_run = run.setting < 0 ? spin_up_scene(run.scene) : replicate_scene(run);
        } catch (...) {
          failure = std::current_exception();
          changed.notify_all();
          return;
        }
        if (run.setting < 0) {
          opt.checkpoint_path = checkpoint_of(run.scene);
          opt.checkpoint_at_end = true;
        } else {
          opt.restart_path = checkpoint_of(run.scene);
          opt.restart_label = "the " + cases[run.scene].label + " spin-up";
        }
        const std::string what = describe_run(run);
        const Scene& scene = *run.scene_run;
        std::fprintf(stderr, "[accuracy %zu/%zu] %s: cells %lldx%lldx%lld, dt_p %.3g s, %s, t %g -> %g s\n", started,
                     runs.size(), what.c_str(), static_cast<long long>(scene.integer("Nx")),
                     static_cast<long long>(scene.integer("Ny")), static_cast<long long>(scene.integer("Nz")),
                     scene.real("dt_p"), scene.text("drag_correction").c_str(),
                     run.setting < 0 ? 0.0 : cases[run.scene].t_branch, scene.real("t_end"));
        lock.unlock();
        RunResult result;
        RunTiming timing;
        try {
          timing = run_one(scene, threads, what, opt, result);
        } catch (...) {
          lock.lock();
          failure = std::current_exception();
          changed.notify_all();
          return;
        }
        lock.lock();
        run.result = std::move(result);
        run.wall = timing.wall;
        run.cpu = timing.cpu;
        run.done = true;
        ++finished;
        std::fprintf(stderr, "    -> %s: wall %.1f s, CPU %.1f s (%zu of %zu runs done)\n", what.c_str(), run.wall,
                     run.cpu, finished, runs.size());
        changed.notify_all();
      }
    };
    {
      const int jobs = std::clamp<int>(o.jobs, 1, static_cast<int>(runs.size()));
      std::vector<std::thread> pool;
      for (int j = 0; j < jobs; ++j) pool.emplace_back(worker);
      for (auto& th : pool) th.join();
    }
    std::filesystem::remove_all(work);
    if (failure) std::rethrow_exception(failure);
  } else {
    // The service: the spin-ups as one sweep per scene, then per scene one
    // sweep of every setting with start_from = its spin-up job and
    // replicates = R (the server derives the same branch_seeds as above).
    ServiceClient svc{o.client.empty() ? default_client_path() : o.client, o.server, o.token_file};
    const std::string dl = (std::filesystem::path(o.out) / ".speed-vs-error-downloads").string();
    const auto take = [&](LadderRun& run, const std::string& file) {
      run.result = read_result_file(file);
      run.wall = run.cpu = run.result.summary.number("wall_seconds");
      run.done = true;
    };
    const auto write_sweep = [&](const std::string& name, const std::string& text) {
      const std::string path = base + "-" + name + ".toml";
      std::ofstream f(path);
      f << text;
      if (!f) throw SolverError("cannot write " + path);
      sweeps_text += "- `" + std::filesystem::path(path).filename().string() + "`";
      return path;
    };
    std::vector<std::string> spin_sweeps;
    for (size_t k = 0; k < cases.size(); ++k) {
      LadderRun& spin = spin_of(k);
      spin.scene_run = spin_up_scene(k);
      const std::string path = write_sweep("spin-up-" + cases[k].label,
                                           sweep_file_text("accuracy-spin-up-" + cases[k].label, "", 1, *spin.scene_run,
                                                           {}, {}));
      spin_sweeps.push_back(submit_sweep(svc, path));
      sweeps_text += ": " + spin_sweeps.back() + "\n";
      std::fprintf(stderr, "[accuracy] %s spin-up submitted as %s\n", cases[k].label.c_str(), spin_sweeps.back().c_str());
    }
    for (size_t k = 0; k < cases.size(); ++k) {
      watch_sweep(svc, spin_sweeps[k]);
      take(spin_of(k), download_sweep(svc, spin_sweeps[k], dl, 1).front());
    }
    if (filter_spin_ups) c_wet = measure_c_wet(spin_of(0).result, spin_of(1).result);
    std::vector<std::string> ladder_sweeps;
    for (size_t k = 0; k < cases.size(); ++k) {
      std::vector<std::map<std::string, SceneValue>> points;
      std::optional<Scene> first;
      for (LadderRun& run : runs)
        if (run.scene == k && run.setting >= 0) {
          run.scene_run = replicate_scene(run);
          if (run.replicate != 0) continue;
          if (!first) first = *run.scene_run;
          std::map<std::string, SceneValue> p;
          for (const char* key : {"Nx", "Ny", "Nz", "dt_p", "dt_g", "output_every", "drag_correction", "c_wet"})
            p[key] = run.scene_run->values.at(key);
          points.push_back(p);
        }
      const std::string path =
          write_sweep("ladder-" + cases[k].label,
                      sweep_file_text("accuracy-ladder-" + cases[k].label, spin_sweeps[k] + "/jobs/0", o.replicates,
                                      *first, {"branch_seed"}, points));
      ladder_sweeps.push_back(submit_sweep(svc, path));
      sweeps_text += ": " + ladder_sweeps.back() + "\n";
      std::fprintf(stderr, "[accuracy] %s ladder submitted as %s (%zu settings x %d replicates)\n",
                   cases[k].label.c_str(), ladder_sweeps.back().c_str(), points.size(), o.replicates);
    }
    for (size_t k = 0; k < cases.size(); ++k) {
      watch_sweep(svc, ladder_sweeps[k]);
      const std::vector<std::string> files =
          download_sweep(svc, ladder_sweeps[k], dl, static_cast<int>(settings[k].size()) * o.replicates);
      // Job p * R + r is replicate r of point (setting) p.
      for (LadderRun& run : runs)
        if (run.scene == k && run.setting >= 0) take(run, files[static_cast<size_t>(run.setting * o.replicates + run.replicate)]);
    }
    std::filesystem::remove_all(dl);
  }

  // ---- rows
  std::vector<Row> rows;
  std::map<std::string, const LadderRun*> refs;  // reference replicate 0 of each scene
  for (size_t k = 0; k < cases.size(); ++k) {
    const SceneCase& sc = cases[k];
    std::vector<Row> scene_rows;
    for (size_t s = 0; s < settings[k].size(); ++s) scene_rows.push_back(row_from(sc, settings[k][s], replicates_of(k, s)));
    const Row ref_row = scene_rows.front();
    const double min_time = sc.label == "wet" ? std::min(kWetSemMinTime, sc.run_end()) : 0.0;
    for (Row r : sem_tol_rows(sc, ref_row, spin_of(k), replicates_of(k, 0), min_time)) scene_rows.push_back(r);
    for (Row& r : scene_rows) {
      set_error(r, ref_row);
      r.number = static_cast<int>(rows.size()) + 1;
      std::fprintf(stderr, "    -> %2d %s %s: %d replicate(s), %s %.1f s, slip/v_t %s, error %+.4f, %s\n", r.number,
                   sc.label.c_str(), r.name.c_str(), r.replicates, cost_name(), r.cost, pm(r.mean, r.sem).c_str(),
                   r.error, r.axis == "reference" ? "reference" : r.within == 1 ? "within" : r.within == 0 ? "outside" : "undecided");
      rows.push_back(r);
    }
    refs.emplace(sc.label, replicates_of(k, 0).front());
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
  for (const auto& [label, ref_run] : refs) {
    // The developed fluidized bed: the reference run's last state, DEM alone
    // (gravity off, as in the fluidized bench), the same positions for each kernel.
    DemSettings ds = ref_run->result.scene.cfd_dem_settings().dem;
    ds.gravity = Vec3{};
    const ParticleSnapshot& f = ref_run->result.final_state;
    const ParticleInit init{f.position, f.velocity, f.angular_velocity};
    const std::string where = "fluidized bed, end of the " + label + " reference replicate 0";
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
    Setting st{"filter"};
    st.grid = 1;
    st.tc_over_dt = 100.0;
    st.substeps = 10;
    const Scene plain = scene_for(fc, st, 1.0, sample_interval, false, o.quick ? 0.002 : 0.05, 0);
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

  std::ostringstream md;
  std::string command = "build/bin/wetbed-bench accuracy";
  for (const auto& a : args) command += " " + a;
  const Scene& s0 = cases.front().base;
  const double dp = s0.real("dp");
  md << "# Speed against error\n\n"
     << "Generated by `" << command << "` (" << utc_now() << "); do not edit by hand: rerun the command"
     << " (the CSV beside this file holds every number, the PNG the plot).\n\n"
     << "- Machine: " << machine_text(threads) << ". "
     << (on_service ? std::string("The runs were jobs of the service at ") + o.server +
                          " (its workers' machines and thread counts are theirs; a run's cost is its wall time as "
                          "its worker measured it)"
         : o.jobs == 1 ? std::string("The runs are timed one after the other")
                       : std::to_string(o.jobs) + " runs at a time (--jobs), one thread each")
     << "; 1-minute load average " << load_start << " at the start, " << load_average()
     << " at the end (a load above the core count means the runs shared the cores with other work and their wall "
        "times are that much longer).\n"
     << "- Cost of a run: its " << cost_name()
     << (g_cost_is_cpu ? std::string(" (one thread: the CPU seconds of the run's own thread, what the wall time is "
                                     "on an idle core; it leaves out time the run waited for the core, but not a "
                                     "core that runs slower: the project's two vCPUs have differed in speed by up to "
                                     "1.6x for minutes, docs/performance.md, so costs carry noise of that order). "
                                     "Wall time is shown too.")
                       : std::string(" (several threads or the service: CPU seconds would add the threads up)."))
     << " A row's cost is the mean over its replicates of one run from the branch point to its end.\n"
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
    md << "- " << sc.label << ": the reference's spin-up from rest to " << fmt("%g", sc.t_branch) << " s ("
       << fmt("%.1f", cost_of(spin_of(&sc - cases.data()).wall, spin_of(&sc - cases.data()).cpu)) << " s "
       << cost_name() << "), then " << o.replicates << " replicate(s) of every setting for " << fmt("%g", sc.t_end)
       << " s each; window means over (" << fmt("%g", sc.window_from()) << ", " << fmt("%g", sc.run_end())
       << "] s.\n";
  md << "- Time series sampled every " << fmt("%g", sample_interval * 1e3) << " ms.\n"
     << "- Total wall time of the ladder: " << fmt("%.0f", ladder_wall) << " s (" << fmt("%.0f", ladder_cpu)
     << " s CPU in this process" << (on_service ? "; the runs' own costs are the workers'" : "") << "); the "
     << runs.size() << " runs' own " << cost_name() << "s add up to " << fmt("%.0f", [&] {
          double sum = 0.0;
          for (const LadderRun& run : runs) sum += cost_of(run.wall, run.cpu);
          return sum;
        }())
     << " s" << (on_service ? " (a sweep submitted before is not run again: its results are downloaded)" : "")
     << ".\n";
  if (on_service) md << "- Sweeps submitted (the files beside this report):\n" << sweeps_text;
  md << "\n"
     << "The **reference** is the finest setting of every ladder at once: cells of "
     << fmt("%.3g", rows.front().cell_over_dp) << " dp (" << rows.front().n[0] << " x " << rows.front().n[1] << " x "
     << rows.front().n[2] << "), dt_p = t_c/100 (t_c = " << fmt("%.3g", collision_time(s0.material()))
     << " s, the dry binary collision time), 5 particle steps per gas step, microscopic drag (Beetstra). "
        "**Common starting state:** every run of every row, the reference's own included, starts from the "
        "reference's developed bed at the end of its spin-up (a branch: docs/model.md, \"Branching a run\"), so no "
        "row pays for or is biased by the start-up transient. **Replicates:** each row runs R replicates that differ "
        "only by branch_seed (replicate 0 the plain branch, the others kicked by 1e-6 v_t; they are independent "
        "after about 40 ms, docs/model.md, \"Replicates of a branch\"). A replicate's value is its mean slip / v_t "
        "over its window; a row's value the mean of its replicates', and its **SE** their standard deviation over "
        "sqrt(R), from independent runs. **Error** = the row's value minus the reference's; **sigma** = sqrt(SE^2 + "
        "SE_ref^2); **t** the two-sided 95 % Student factor for the Welch degrees of freedom of that difference. "
        "*within ref SE*: **yes** when |error| <= SE_ref and the row's own SE is no larger than SE_ref (it resolves "
        "differences that small and shows none); **no** when |error| - t sigma > SE_ref (outside it beyond noise); "
        "**undecided** otherwise (the noise is too large to tell), and for a row with fewer than two replicates. "
        "The # column numbers the points of the plot.\n\n";

  for (const auto& sc : cases) {
    const Row* ref = nullptr;
    for (const Row& r : rows)
      if (r.scene == sc.label && r.axis == "reference") ref = &r;
    md << "## " << (sc.label == "dry" ? "Dry" : "Wet") << " scene\n\n"
       << "| # | axis | setting | cells | dt_p / t_c | substeps | drag | replicates | t s | " << cost_name()
       << " s | wall s | x cheaper | slip / v_t ± SE | Z | error ± sigma | t | error / sigma | within ref SE |\n"
       << "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n";
    for (const Row& r : rows) {
      if (r.scene != sc.label) continue;
      const std::string drag = r.correction == "none"           ? "none"
                               : r.correction == "dry-filtered" ? "H_dry"
                                                                : "H_wet (c_wet " + fmt("%.3g", r.c_wet) + ")";
      const bool has_sigma = std::isfinite(r.sigma) && r.sigma > 0.0;
      md << "| " << r.number << " | " << r.axis << " | " << r.name
         << (r.axis == "sem_tol" && !r.reached ? " (not reached in every replicate: those run to their end)" : "")
         << " | " << r.n[0] << "x" << r.n[1] << "x" << r.n[2] << " (" << fmt("%.3g", r.cell_over_dp) << " dp) | 1/"
         << fmt("%.0f", 1.0 / r.dt_p_over_tc) << " | " << r.substeps << " | " << drag << " | "
         << (r.one_run ? std::string("1 (one run: cut in the spin-up)") : std::to_string(r.replicates)) << " | "
         << fmt("%.3g", r.t_simulated) << (r.axis == "sem_tol" ? " (from 0)" : "") << " | " << fmt("%.1f", r.cost)
         << " | " << fmt("%.1f", r.wall) << " | " << fmt("%.2f", r.speedup) << " | " << pm(r.mean, r.sem)
         << (r.domain_limited ? " (domain-limited)" : "") << " | " << fmt("%.3g", r.Z) << " | "
         << (r.axis == "reference" ? std::string("0")
             : has_sigma           ? fmt("%+.4f", r.error) + " ± " + fmt("%.4f", r.sigma)
                                   : fmt("%+.4f", r.error) + " (no SE)")
         << " | " << (r.axis == "reference" || !std::isfinite(r.t_factor) ? std::string() : fmt("%.2f", r.t_factor))
         << " | " << (r.axis == "reference" ? std::string() : has_sigma ? fmt("%.1f", r.error / r.sigma) : std::string("n/a"))
         << " | " << (r.axis == "reference" ? "" : r.within == 1 ? "yes" : r.within == 0 ? "no" : "undecided") << " |\n";
    }
    md << "\n";
    int decided = 0, total = 0;
    for (const Row& r : rows)
      if (r.scene == sc.label && r.axis != "reference") {
        ++total;
        decided += r.within != -1 ? 1 : 0;
      }
    md << decided << " of " << total << " rows decided (within or outside).";
    if (ref && ref->domain_limited)
      md << " In this box the wet agglomerates span the domain (domain-limited, as the study flags such scenes): "
            "the slip is the box's, not an unbounded bed's.";
    md << "\n\n";
  }
  md << "sem_tol rows: each reference replicate is a run from rest (the spin-up, then its branch), cut where a run "
        "with that `sem_tol` would have stopped (steady, not drifting, SEM below the tolerance; the solver checks at "
        "every sample, and runs are deterministic, so the cut is exact), with its cost to that time (the spin-up's "
        "and the branch's, each linear in simulated time). The tolerances are multiples of the SEM of reference "
        "replicate 0's whole run from rest (SEM_run: 8, 4, 2, 1.2), wet rows may stop only from sem_min_time = "
     << fmt("%g", kWetSemMinTime)
     << " s (or the run's end, if sooner) on (docs/analysis.md). Where every replicate's cut falls inside the "
        "shared spin-up, the replicates are the same run: the row shows that run's batch-means SEM and has no "
        "verdict.\n\n"
     << "The coarse-grid rows use the 9.2 dp grid of the grid ladder; its uncorrected row is the grid ladder's last. "
     << "c_wet = " << fmt("%.3f", c_wet.value) << ": " << c_wet.note << ".\n\n"
     << "No `drag_update` axis: the coupling already computes each particle's drag coefficient and gas velocity "
        "once per gas step and applies them with the particle's current velocity in every sub-step (what issue 22 "
        "proposed as `gas-step`; docs/performance.md), so there is no second setting to compare.\n\n"
     << "![cost against error](speed-vs-error.png)\n\n";

  // Cheaper settings that keep the error within the reference's SE.
  md << "## Model only what a scene needs\n\n"
     << "### Cheaper settings within the reference's standard error\n\n";
  bool any = false;
  for (const auto& sc : cases) {
    std::vector<std::string> ok, bad, open;
    for (const Row& r : rows) {
      if (r.scene != sc.label || r.axis == "reference") continue;
      const std::string item = "#" + std::to_string(r.number) + " " + r.name + " (" +
                               wetbed_bench::relative_cost(r.speedup) + ", error " + fmt("%+.4f", r.error) + ")";
      (r.within == 1 ? ok : r.within == 0 ? bad : open).push_back(item);
    }
    const Row* ref = nullptr;
    for (const Row& r : rows)
      if (r.scene == sc.label && r.axis == "reference") ref = &r;
    md << "- " << sc.label << " (reference SE " << fmt("%.4f", ref ? ref->sem : 0.0) << "): ";
    if (ok.empty()) md << "none";
    for (size_t k = 0; k < ok.size(); ++k) md << (k ? "; " : "") << ok[k];
    md << ".\n  Outside it: ";
    if (bad.empty()) md << "none";
    for (size_t k = 0; k < bad.size(); ++k) md << (k ? "; " : "") << bad[k];
    md << ".\n  Undecided (noise too large): ";
    if (open.empty()) md << "none";
    for (size_t k = 0; k < open.size(); ++k) md << (k ? "; " : "") << open[k];
    md << ".\n";
    any = true;
  }
  if (!any) md << "(no rows)\n";
  md << "\nAn undecided row needs more replicates (`--replicates`) or longer runs (`--t-end`) to be told apart "
        "from the reference.\n\n";
  md << "### Cost per particle-step: dry, wet CLBV, wet LT\n\n"
     << "DEM alone (the kernel each scene compiles: no bridge work when dry, no liquid bookkeeping without LT), "
     << steps << " steps after " << warmup << " warm-up steps, median of " << repeats << ", " << threads
     << " thread(s), " << cost_name() << ". Wet: Bo " << fmt("%g", c.Bo) << ", Lambda " << fmt("%g", c.Lambda)
     << ". The developed-bed rows restart the DEM from reference replicate 0's final positions and velocities (gravity "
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
  md << "\nThe coupled reference replicates 0 themselves, from the branch point (" << cost_name()
     << " over particle-steps; the DEM's share from the run's own DEM / gas / coupling timers):\n\n";
  for (const auto& [label, ref_run] : refs) {
    const Summary& s = ref_run->result.summary;
    const double share = s.number("seconds_dem") / s.number("wall_seconds");
    const Row* ref_row = nullptr;
    for (const Row& r : rows)
      if (r.scene == label && r.axis == "reference") ref_row = &r;
    const double per = 1e9 * cost_of(ref_run->wall, ref_run->cpu) / static_cast<double>(ref_row->particle_steps);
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
     << "Options: `--box small|medium|study` (18.4, 36.8 dp wide or the study's 0.008 m; 4 x as tall), "
        "`--replicates R`, `--branch-at S` (the spin-up), `--t-end S` (each run after the branch point), "
        "`--settle S`, `--threads T`, `--jobs J`, `--scene FILE` (one gas scene instead of the two references), "
        "`--c-wet C`, `--out DIR`, `--server ADDR` (the runs as sweeps of the service; `--client`, `--token-file`), "
        "`--quick` (a few ms per run: a smoke test of the machinery, the numbers mean nothing). "
        "`wetbed-bench accuracy --help` says more.\n";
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

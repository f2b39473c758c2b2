// wetbed-bench: speed measurements. Prints one JSON line per run; tests never
// depend on timings, benchmarks only report them.
#include <omp.h>

#include <array>
#include <chrono>
#include <cstdio>
#include <iostream>
#include <map>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "bench_common.hpp"
#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/io/checkpoint.hpp"
#include "wetbed/core/errors.hpp"
#include "wetbed/scene/presets.hpp"
#include "wetbed/scene/scene.hpp"

namespace {

using wetbed_bench::BenchArgs;
using wetbed_bench::CommonArgs;

// The usage text, one synopsis and one description per benchmark: `--help`
// prints them all, `wetbed-bench BENCH --help` one benchmark's, a usage
// error the benchmark's synopsis.
const char* kHeader = R"(wetbed-bench: speed benchmarks (one JSON line per run on stdout)

Usage:
)";

const char* kDemSynopsis = R"(  wetbed-bench dem --phi PHI [--Bo BO --Lambda L] [--steps N] [--threads T]
                   [--warmup N] [--seed S] [--skin SKIN_OVER_DP] [--frictionless]
                   [--no-quiet-flight] [--pair-mode auto|lanes|one]
)";

const char* kDemHelp = R"(
dem   The homogeneous-cooling scene in the default box (0.008 x 0.032 x 0.008 m,
      Table 1 particles and contacts), random non-overlapping positions, random
      velocities of rms 0.1 m/s per component, dt 1e-6 s. Timed: N steps after
      the warm-up (default N = 2000, warm-up 100). Keys printed: particles,
      steps, wall_s, particle_steps_per_s, contacts_per_particle,
      bridges_per_particle (both 2 x pairs / particles: partners per
      particle), pairs_per_particle (pairs touching or bridged or both,
      each once, over the particles), thread_ns_per_particle_step (threads
      x wall over particle steps), threads, variant, neighbor_rebuilds,
      dem_thread_shares (the fraction of the particles each thread took in
      the last step, cut by the threads' measured speeds: uneven fractions
      mean uneven cores), quiet_share (the share of the particle steps taken
      in quiet flight, out of reach of any pair force: docs/dem-model.md).
      --no-quiet-flight steps every particle through the pair pass (same
      results, to time what quiet flight saves). --pair-mode auto|lanes|one:
      the pair law over lanes of pairs where pairs are dense (auto, the
      default), always, or one pair at a time; the same results
      (docs/dem-model.md, "Pair lanes").
)";

const char* kFluidizedSynopsis = R"(  wetbed-bench fluidized --phi PHI [--Bo BO --Lambda L] [--steps N] [--threads T]
                   [--warmup N] [--seed S] [--preconditioner spectral|ic|diagonal]
                   [--no-dem-only] [--no-quiet-flight] [--pair-mode ...]
  wetbed-bench fluidized --from CHECKPOINT [--steps N] [--threads T] [--warmup N]
                   [--preconditioner ...] [--no-dem-only] [--no-quiet-flight]
                   [--pair-mode ...]
)";

const char* kFluidizedHelp = R"(
fluidized  The default fluidized scene (18 x 72 x 18 cells of 3.07 dp, Table 1
      values, dry unless Bo > 0), started as a run starts: particles at rest,
      gas at the homogeneous slip. N particle steps are timed (default 2000,
      a whole number of gas steps) after the warm-up (default 200). Then, unless
      --no-dem-only, the DEM alone is timed on the same particles for the same
      N steps. --from CHECKPOINT starts instead from a checkpoint that
      `wetbed-worker run` wrote for a fluidized scene (its scene, its state;
      --phi, --Bo, --Lambda and --seed are then refused). From rest the
      particles barely collide and the DEM is at its cheapest; a checkpoint
      of a developed bed, where they collide and cluster, times what most
      of a run costs. Keys printed: particles, cells, steps, wall_s,
      particle_steps_per_s, fraction_dem, fraction_gas, fraction_coupling,
      pressure_iterations_mean, dem_only_particle_steps_per_s,
      coupled_over_dem_only (wall-time ratio),
      dem_only_coupled_kernel_particle_steps_per_s (the DEM alone through the
      coupled kernel with zero drag: same trajectory, the kernel's own cost),
      coupled_dem_pass_over_dem_only (the coupled run's DEM time over the DEM
      alone's), neighbor_rebuilds and dem_only_neighbor_rebuilds (Verlet list
      rebuilds in the timed steps), dem_thread_shares (as for dem, the
      coupled run's), threads, gas_threads (the threads the gas step ran
      on at the end: the team's, or one where one measured faster),
      pairs_per_particle (pairs touching or bridged or both at the end of
      the timed steps, each once, over the particles),
      dem_only_thread_ns_per_particle_step (threads x the DEM alone's wall
      over its particle steps: with pairs_per_particle, the cost of a
      pair), variant, t_start_s (simulated
      time when the timing starts), from (the checkpoint, or ""),
      gas_phases_s (the timed steps' gas seconds by phase: explicit_terms,
      predictor, pressure, projection; they add up to fraction_gas x wall_s)
      and coupling_phases_s (deposit, deposit_sums, gather; they add up to
      fraction_coupling x wall_s). The DEM-alone runs are best of two.
)";

const char* kFftWisdomSynopsis = R"(  wetbed-bench fft-wisdom [--grid NXxNYxNZ ...]
)";

const char* kFftWisdomHelp = R"(
fft-wisdom  Plans the pressure preconditioner's FFTs with FFTW_PATIENT on this
      machine and prints them as FFTW wisdom in the form of
      solver/src/gas/pressure_fft_wisdom.inc, which the solver ships: grids in it
      get the measured plans (without timing anything at run time, so results
      stay deterministic), other grids FFTW_ESTIMATE's. Default grids: 6x24x6,
      9x36x9, 12x48x12, 18x72x18, 24x96x24, 36x144x36. Run on an idle machine.
)";

const char* kAccuracySynopsis = R"(  wetbed-bench accuracy [--scene FILE] [--quick] [--out DIR] [--threads T]
                   [--box small|medium|study] [--replicates R] [--branch-at S]
                   [--t-end S] [--settle S] [--c-wet C] [--jobs J]
                   [--server ADDR [--client PATH] [--token-file FILE]]
                   [--phi PHI] [--Bo BO --Lambda L] [--seed S] [--steps N]
)";

const char* kAccuracyHelp = R"(
accuracy  Speed against error: the fluidized reference scene (phi 0.05, dry and
      wet Bo 10 / Lambda 0.0061; --scene FILE runs that scene instead) over a
      ladder of settings: fluid cells of about 2, 3.07, 4.6, 6.1, 9.2 dp;
      dt_p = t_c/100, t_c/50, t_c/25; 5, 10, 20 particle steps per gas step;
      the 9.2 dp grid with the dry- and wet-filtered drag corrections; sem_tol
      cuts. The reference (the finest setting) first runs from rest to
      --branch-at S (default: dry 0.3 s, wet 0.4 s), its spin-up; then every
      setting, the reference too, runs --replicates R times (default 4) from
      that developed bed, each replicate with its own branch_seed, for --t-end
      S (default: dry 0.35 s, wet 0.3 s). A replicate's value is its mean
      slip / v_t after --settle S (default 0.1 s) past the branch point; a
      row's error is its replicates' mean minus the reference's, with the
      standard error of their spread. Then the cost of the physics variants
      (dry, wet CLBV, wet LT per particle-step), the memory of DEM-only
      presets, and the cost of the filtered-drag analysis. Writes
      DIR/speed-vs-error.md, .csv and .png (gnuplot; default DIR docs). Boxes:
      small 18.4 dp wide (default), medium 36.8 dp, study 0.008 m (Table 1),
      all 4 x as tall. --quick: runs of a few ms, for tests (2 replicates).
      --c-wet fixes H_wet = C H_dry (default: measured from the two spin-ups'
      filtered drag). --jobs J runs J ladder runs at once, each on one thread
      (needs --threads 1; the results are the same, each run's cost is its own
      thread's CPU time). --server ADDR submits the same runs as sweeps of a
      wetbed-server instead (the spin-ups, then one sweep per scene with
      start_from and replicates; the sweep files are written beside the
      report), waits for its workers, downloads the results and writes the
      same report; it calls the wetbed client (--client, default the one
      beside this program) with --token-file FILE or $WETBED_TOKEN. --steps:
      DEM steps timed per physics variant (default 2000). Progress on stderr.
)";

const char* kExitCodes = R"(
Exit codes: 0 ok (also --help), 2 usage error (an unknown benchmark or option, a missing or bad
value: the message names it) or a benchmark that cannot run (a scene without particles, no
gnuplot, an unreadable checkpoint).
)";

struct BenchText {
  const char* name;
  const char* synopsis;
  const char* help;
};
const BenchText kBenches[] = {{"dem", kDemSynopsis, kDemHelp},
                              {"fluidized", kFluidizedSynopsis, kFluidizedHelp},
                              {"fft-wisdom", kFftWisdomSynopsis, kFftWisdomHelp},
                              {"accuracy", kAccuracySynopsis, kAccuracyHelp}};

// One benchmark as one JSON line on stdout (reals in shortest round-trip form).
void print_line(const nlohmann::ordered_json& line) {
  std::printf("%s\n", line.dump(-1, ' ', false, nlohmann::ordered_json::error_handler_t::replace).c_str());
  std::fflush(stdout);
}
int bench_dem(const std::vector<std::string>& args) {
  CommonArgs c;
  BenchArgs cli("dem");
  cli.add_common(c);
  cli.value("--skin");
  cli.flag("--frictionless");
  if (!cli.parse(args)) return 0;
  const double skin = cli.given("--skin") ? cli.number("--skin") : -1.0;
  const bool frictionless = cli.given("--frictionless");
  const double phi = c.phi, Bo = c.Bo, Lambda = c.Lambda;
  const int64_t steps = c.steps, warmup = c.warmup, seed = c.seed;
  std::map<std::string, wetbed::SceneValue> v = {
      {"phi", phi}, {"Bo", Bo}, {"Lambda", Lambda}, {"rms_velocity", 0.1}, {"seed", seed}, {"friction", !frictionless}};
  if (skin > 0) v["neighbor_skin_over_dp"] = skin;
  const wetbed::Scene scene = wetbed::make_scene(wetbed::Preset::HomogeneousCooling, v);
  auto engine = wetbed::make_dem_engine(scene.dem_settings(), wetbed::initial_state(scene));
  engine->set_quiet_flight(c.quiet_flight);
  engine->set_pair_mode(c.pair_mode);
  // Per-particle figures of no particles would print as nan (not JSON).
  if (engine->particle_count() == 0)
    throw wetbed::SceneError("--phi " + wetbed_bench::fmt_g(phi) + " gives no particle in the box: nothing to time");
  engine->step(warmup);
  const int64_t rebuilds0 = engine->neighbor_rebuilds();
  const int64_t quiet0 = engine->quiet_particle_steps();
  const auto t0 = std::chrono::steady_clock::now();
  engine->step(steps);
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const auto d = engine->diagnostics();
  const double n = static_cast<double>(engine->particle_count());
  const double particle_steps = n * static_cast<double>(steps);
  nlohmann::ordered_json out;
  out["bench"] = "dem";
  out["phi"] = phi;
  out["Bo"] = Bo;
  out["Lambda"] = Lambda;
  out["particles"] = engine->particle_count();
  out["steps"] = steps;
  out["wall_s"] = wall;
  out["particle_steps_per_s"] = particle_steps / wall;
  out["contacts_per_particle"] = 2.0 * static_cast<double>(d.contacts) / n;
  out["bridges_per_particle"] = 2.0 * static_cast<double>(d.bridges) / n;
  out["threads"] = omp_get_max_threads();
  out["variant"] = engine->variant();
  out["neighbor_rebuilds"] = engine->neighbor_rebuilds() - rebuilds0;
  out["cutoff_over_dp"] = engine->cutoff() / scene.real("dp");
  out["pairs_per_particle"] = static_cast<double>(d.interacting_pairs) / n;
  out["thread_ns_per_particle_step"] = omp_get_max_threads() * wall * 1e9 / particle_steps;
  out["dem_thread_shares"] = engine->thread_shares();
  out["quiet_share"] = static_cast<double>(engine->quiet_particle_steps() - quiet0) / particle_steps;
  print_line(out);
  return 0;
}


int bench_fluidized(const std::vector<std::string>& args) {
  CommonArgs c;
  c.warmup = 200;
  BenchArgs cli("fluidized");
  cli.add_common(c);
  const std::string& preconditioner_text = cli.value("--preconditioner");
  const std::string& from = cli.value("--from");
  cli.flag("--no-dem-only");
  if (!cli.parse(args)) return 0;
  const std::string preconditioner = cli.given("--preconditioner") ? preconditioner_text : "spectral";
  const bool dem_only = !cli.given("--no-dem-only");
  bool scene_flags = false;
  for (const char* a : {"--phi", "--Bo", "--Lambda", "--seed"}) scene_flags = scene_flags || cli.given(a);
  if (!from.empty() && scene_flags)
    throw wetbed::SceneError("--from takes the scene from the checkpoint; drop --phi, --Bo, --Lambda and --seed");
  const int64_t steps = c.steps, warmup = c.warmup;
  wetbed::Checkpoint checkpoint;
  if (!from.empty()) checkpoint = wetbed::read_checkpoint(from);
  const wetbed::Scene scene =
      from.empty() ? wetbed::make_scene(wetbed::Preset::Fluidized,
                                        {{"phi", c.phi}, {"Bo", c.Bo}, {"Lambda", c.Lambda}, {"seed", c.seed}})
                   : wetbed::parse_scene(checkpoint.scene_toml, from);
  if (scene.preset != wetbed::Preset::Fluidized)
    throw wetbed::SceneError("--from " + from + ": the checkpoint is not of a fluidized scene");
  const double phi = scene.real("phi"), Bo = scene.real("Bo"), Lambda = scene.real("Lambda");
  wetbed::CfdDemSettings cs = scene.cfd_dem_settings();
  if (preconditioner == "ic") cs.gas.preconditioner = wetbed::PressurePreconditioner::IncompleteCholesky;
  else if (preconditioner == "diagonal") cs.gas.preconditioner = wetbed::PressurePreconditioner::Diagonal;
  else if (preconditioner != "spectral")
    throw wetbed::SceneError("--preconditioner expects spectral, ic or diagonal, got '" + preconditioner + "'");
  const wetbed::GasProperties gp{scene.real("rho_g"), scene.real("mu_g")};
  const double slip = wetbed::with_drag_law(cs.drag, [&](auto law) {
    return wetbed::homogeneous_slip<decltype(law)>(phi, scene.real("dp"), scene.real("rho_p"), scene.real("g"), gp);
  });
  cs.initial_gas_velocity = {0.0, slip, 0.0};
  wetbed::CfdDem sim(cs, wetbed::initial_state(scene));
  if (sim.dem().particle_count() == 0)
    throw wetbed::SceneError("the scene has no particle: nothing to time");
  if (!from.empty()) sim.load_state(checkpoint.state);
  sim.dem().set_quiet_flight(c.quiet_flight);
  sim.dem().set_pair_mode(c.pair_mode);
  const int sub = sim.substeps();
  if (steps % sub != 0 || warmup % sub != 0)
    throw wetbed::SceneError("--steps and --warmup must be whole numbers of gas steps (" + std::to_string(sub) +
                             " particle steps each)");
  sim.step(warmup / sub);
  const double t_start = sim.time();
  const double dem0 = sim.seconds_dem(), gas0 = sim.seconds_gas(), cpl0 = sim.seconds_coupling();
  const wetbed::GasPhaseSeconds gas_phases0 = sim.gas().phase_seconds();
  const wetbed::CouplingPhaseSeconds coupling_phases0 = sim.coupling_phase_seconds();
  const int64_t rebuilds0 = sim.dem().neighbor_rebuilds();
  const int64_t quiet0 = sim.dem().quiet_particle_steps();
  double iterations = 0.0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int64_t k = 0; k < steps / sub; ++k) {
    sim.step(1);
    iterations += sim.last_gas_report().pressure_iterations;
  }
  const double wall = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double n = static_cast<double>(sim.dem().particle_count());
  const double pairs_per_particle = static_cast<double>(sim.dem().diagnostics().interacting_pairs) / n;
  const double t_dem = sim.seconds_dem() - dem0, t_gas = sim.seconds_gas() - gas0, t_cpl = sim.seconds_coupling() - cpl0;
  const int64_t rebuilds = sim.dem().neighbor_rebuilds() - rebuilds0;
  const wetbed::GasPhaseSeconds& gp1 = sim.gas().phase_seconds();
  const wetbed::CouplingPhaseSeconds& cp1 = sim.coupling_phase_seconds();
  const double quiet_share = static_cast<double>(sim.dem().quiet_particle_steps() - quiet0) / (n * static_cast<double>(steps));
  double dem_only_rate = 0.0, dem_kernel_rate = 0.0, dem_only_quiet_share = 0.0;
  int64_t dem_only_rebuilds = 0;
  if (dem_only) {
    // The same particles, DEM alone (gravity off: the granular gas moves on
    // with the velocities it has). Then the same again through the coupled
    // kernel with zero drag: the same trajectory (K = 0 adds exactly zero),
    // so the difference is the coupled pass's own cost (it reads the drag
    // arrays), not a change of physics. Best of two
    // each, alternating, against the noise of a shared machine.
    const wetbed::ParticleSnapshot snap = sim.dem().snapshot();
    wetbed::ParticleInit init{snap.position, snap.velocity, snap.angular_velocity};
    wetbed::DemSettings ds = cs.dem;
    ds.gravity = wetbed::Vec3{};
    for (int repeat = 0; repeat < 2; ++repeat)
      for (const bool coupled_kernel : {false, true}) {
        auto engine = wetbed::make_dem_engine(ds, init, coupled_kernel);
        engine->set_quiet_flight(c.quiet_flight);
        engine->set_pair_mode(c.pair_mode);
        const int64_t q0 = engine->quiet_particle_steps();
        const auto t1 = std::chrono::steady_clock::now();
        const int64_t b0 = engine->neighbor_rebuilds();
        engine->step(steps);
        dem_only_rebuilds = engine->neighbor_rebuilds() - b0;
        dem_only_quiet_share = static_cast<double>(engine->quiet_particle_steps() - q0) / (n * static_cast<double>(steps));
        const double r =
            n * static_cast<double>(steps) / std::chrono::duration<double>(std::chrono::steady_clock::now() - t1).count();
        double& best = coupled_kernel ? dem_kernel_rate : dem_only_rate;
        best = std::max(best, r);
      }
  }
  const double rate = n * static_cast<double>(steps) / wall;
  nlohmann::ordered_json out;
  out["bench"] = "fluidized";
  out["phi"] = phi;
  out["Bo"] = Bo;
  out["Lambda"] = Lambda;
  out["particles"] = static_cast<int64_t>(n);
  out["cells"] = cs.gas.grid.cells();
  out["steps"] = steps;
  out["wall_s"] = wall;
  out["particle_steps_per_s"] = rate;
  out["fraction_dem"] = t_dem / wall;
  out["fraction_gas"] = t_gas / wall;
  out["fraction_coupling"] = t_cpl / wall;
  out["pressure_iterations_mean"] = iterations / static_cast<double>(steps / sub);
  out["preconditioner"] = preconditioner;
  out["dem_only_particle_steps_per_s"] = dem_only_rate;
  out["coupled_over_dem_only"] = dem_only_rate > 0 ? dem_only_rate / rate : 0.0;
  out["dem_only_coupled_kernel_particle_steps_per_s"] = dem_kernel_rate;
  out["coupled_dem_pass_over_dem_only"] = dem_only_rate > 0 ? dem_only_rate * t_dem / (n * static_cast<double>(steps)) : 0.0;
  out["neighbor_rebuilds"] = rebuilds;
  out["dem_only_neighbor_rebuilds"] = dem_only_rebuilds;
  out["threads"] = omp_get_max_threads();
  out["gas_threads"] = sim.gas_threads();
  out["variant"] = sim.dem().variant();
  out["t_start_s"] = t_start;
  out["from"] = from;
  out["pairs_per_particle"] = pairs_per_particle;
  out["dem_only_thread_ns_per_particle_step"] = dem_only_rate > 0 ? omp_get_max_threads() * 1e9 / dem_only_rate : 0.0;
  out["dem_thread_shares"] = sim.dem().thread_shares();
  out["gas_phases_s"] = {{"explicit_terms", gp1.explicit_terms - gas_phases0.explicit_terms},
                         {"predictor", gp1.predictor - gas_phases0.predictor},
                         {"pressure", gp1.pressure - gas_phases0.pressure},
                         {"projection", gp1.projection - gas_phases0.projection}};
  out["coupling_phases_s"] = {{"deposit", cp1.deposit - coupling_phases0.deposit},
                              {"deposit_sums", cp1.deposit_sums - coupling_phases0.deposit_sums},
                              {"gather", cp1.gather - coupling_phases0.gather}};
  out["quiet_share"] = quiet_share;
  out["dem_only_quiet_share"] = dem_only_quiet_share;
  print_line(out);
  return 0;
}

// Measures FFTW_PATIENT plans for the pressure preconditioner and prints them
// as solver/src/gas/pressure_fft_wisdom.inc (the planning is timed, so run it on
// an idle machine of the kind the solver runs on).
int fft_wisdom(const std::vector<std::string>& args) {
  BenchArgs cli("fft-wisdom");
  const std::vector<std::string>& grid_texts = cli.values("--grid");
  if (!cli.parse(args)) return 0;
  std::vector<std::array<int, 3>> grids;
  for (const std::string& text : grid_texts) {
    std::array<int, 3> n{};
    char x1 = 0, x2 = 0;
    std::istringstream in(text);
    if (!(in >> n[0] >> x1 >> n[1] >> x2 >> n[2]) || x1 != 'x' || x2 != 'x' || !in.eof() || n[0] < 1 || n[1] < 1 ||
        n[2] < 1 || n[0] > 4096 || n[1] > 4096 || n[2] > 4096)
      throw wetbed::cli::UsageError("--grid '" + text + "' is not NXxNYxNZ with each 1 to 4096");
    grids.push_back(n);
  }
  if (grids.empty()) grids = {{6, 24, 6}, {9, 36, 9}, {12, 48, 12}, {18, 72, 18}, {24, 96, 24}, {36, 144, 36}};
  std::cout << "// FFTW_PATIENT wisdom for the pressure preconditioner's transforms, made by\n// `wetbed-bench fft-wisdom";
  for (const auto& n : grids) std::cout << " --grid " << n[0] << "x" << n[1] << "x" << n[2];
  std::cout << "`.\n// Regenerate it only on purpose: results on these grids change at round-off.\n"
            << "constexpr const char* kPressureFftWisdom = R\"wisdom(" << wetbed::measure_pressure_fft_wisdom(grids)
            << ")wisdom\";\n";
  return 0;
}

}  // namespace

std::string wetbed_bench::usage(const std::string& bench) {
  std::string out = kHeader;
  for (const BenchText& b : kBenches) {
    if (!bench.empty() && bench != b.name) continue;
    if (bench.empty() && b.name != kBenches[0].name) out += "\n";
    out += std::string(b.synopsis) + b.help;
  }
  return out + kExitCodes;
}

std::string wetbed_bench::synopsis(const std::string& bench) {
  for (const BenchText& b : kBenches)
    if (bench == b.name) return b.synopsis;
  return "";
}

// Each benchmark parses its own words (BenchArgs, on CLI11). A usage error
// names the benchmark and repeats its synopsis; a benchmark that cannot run
// says why; both exit 2.
int main(int argc, char** argv) {
  std::vector<std::string> args(argv + 1, argv + argc);
  if (args.empty() || args[0] == "--help" || args[0] == "-h") {
    std::cout << wetbed_bench::usage();
    return args.empty() ? 2 : 0;
  }
  const std::string cmd = args[0];
  args.erase(args.begin());
  try {
    if (cmd == "dem") return bench_dem(args);
    if (cmd == "fluidized") return bench_fluidized(args);
    if (cmd == "accuracy") return wetbed_bench::bench_accuracy(args);
    if (cmd == "fft-wisdom") return fft_wisdom(args);
  } catch (const wetbed::cli::UsageError& e) {
    std::cerr << "wetbed-bench " << cmd << ": " << e.what() << "\n\nUsage:\n"
              << wetbed_bench::synopsis(cmd) << "(wetbed-bench " << cmd << " --help: what each option does)\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "wetbed-bench: " << e.what() << "\n";
    return 2;
  }
  std::cerr << "wetbed-bench: unknown benchmark '" << cmd << "' (dem, fluidized, fft-wisdom, accuracy)\n\n"
            << wetbed_bench::usage();
  return 2;
}

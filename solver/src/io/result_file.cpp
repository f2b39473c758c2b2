#include "wetbed/io/result_file.hpp"

#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "io/h5.hpp"
#include "wetbed/io/build_info.hpp"

namespace wetbed {
namespace {

void fsync_path(const std::string& path) {
  const int fd = ::open(path.c_str(), O_RDONLY);
  if (fd < 0) throw IoError("cannot reopen " + path + " to fsync it");
  const int rc = ::fsync(fd);
  ::close(fd);
  if (rc != 0) throw IoError("fsync of " + path + " failed");
}

void write_vec_if(hid_t g, const char* name, const std::vector<Vec3>& v, const char* units, const char* desc) {
  if (!v.empty()) h5::dataset(g, name, v, units, desc);
}
void write_if(hid_t g, const char* name, const std::vector<double>& v, const char* units, const char* desc) {
  if (!v.empty()) h5::dataset(g, name, v, units, desc);
}

void write_timeseries(hid_t file, const TimeSeries& ts, size_t particles) {
  h5::Handle g = h5::create_group(file, "timeseries");
  h5::describe(g, "", "time series sampled every output_every particle steps");
  h5::dataset(g, "time", ts.time, "s", "simulated time");
  h5::dataset(g, "kinetic_energy", ts.kinetic_energy, "J", "translational kinetic energy of all particles");
  h5::dataset(g, "rotational_energy", ts.rotational_energy, "J", "rotational kinetic energy of all particles");
  h5::dataset(g, "elastic_energy", ts.elastic_energy, "J", "energy stored in the contact springs");
  h5::dataset(g, "momentum", ts.momentum, "kg m/s", "total particle linear momentum (samples x 3)");
  h5::dataset(g, "contacts", ts.contacts, "1", "number of pairs in contact");
  h5::dataset(g, "bridges", ts.bridges, "1", "number of liquid bridges");
  std::vector<double> z(ts.bridges.size(), 0.0);
  for (size_t k = 0; k < z.size() && particles > 0; ++k)
    z[k] = 2.0 * static_cast<double>(ts.bridges[k]) / static_cast<double>(particles);
  h5::dataset(g, "Z", z, "1", "bridge coordination number, 2 bridges / particles");
  h5::dataset(g, "liquid_total", ts.liquid_total, "m^3", "liquid on particles plus in bridges");
  h5::dataset(g, "max_overlap_over_dp", ts.max_overlap_over_dp, "1", "largest contact overlap over dp");
  write_vec_if(g, "slip", ts.slip, "m/s", "slip velocity: Favre-averaged gas velocity minus mean particle velocity (N x 3)");
  write_if(g, "slip_over_vt", ts.slip_over_vt, "1", "vertical (y) slip velocity over the terminal velocity v_t");
  write_vec_if(g, "gas_velocity_favre", ts.gas_velocity_favre, "m/s",
               "Favre (mass-weighted) mean gas velocity, sum eps u / sum eps (N x 3)");
  write_vec_if(g, "particle_velocity_mean", ts.particle_velocity_mean, "m/s", "mean particle velocity (N x 3)");
  write_if(g, "granular_temperature", ts.granular_temperature, "m^2/s^2",
           "granular temperature (1/3) <|v - <v>|^2> of the particles");
  if (!ts.pressure_iterations.empty())
    h5::dataset(g, "pressure_iterations", ts.pressure_iterations, "1",
                "conjugate-gradient iterations of the pressure equation at the sampled gas step");
  write_if(g, "pressure_residual", ts.pressure_residual, "1",
           "relative residual of the pressure equation at the sampled gas step");
  write_if(g, "continuity_residual", ts.continuity_residual, "1",
           "|div(eps u) + d(eps)/dt| over its value before the projection (2-norms), sampled gas step");
  if (!ts.phi_clamped_cells.empty())
    h5::dataset(g, "phi_clamped_cells", ts.phi_clamped_cells, "1",
                "cells whose deposited phi exceeded phi_max and was clamped, at the sampled gas step "
                "(-1: not recorded)");
}

void write_final(hid_t file, const ParticleSnapshot& s) {
  h5::Handle g = h5::create_group(file, "final");
  h5::describe(g, "", "particle state at the end of the run, rows in particle id order");
  h5::dataset(g, "position", s.position, "m", "particle centre (N x 3)");
  h5::dataset(g, "velocity", s.velocity, "m/s", "particle velocity (N x 3)");
  h5::dataset(g, "angular_velocity", s.angular_velocity, "rad/s", "particle angular velocity (N x 3)");
  if (!s.free_liquid.empty()) h5::dataset(g, "free_liquid", s.free_liquid, "m^3", "free liquid on each particle (LT)");
}

// The group name of snapshot k under /snapshots, as the XDMF file refers to it.
std::string snapshot_name(size_t k) {
  char name[24];
  std::snprintf(name, sizeof name, "%04zu", k);
  return name;
}

void write_filtered_drag(hid_t file, const FilteredDragTable& t) {
  h5::Handle g = h5::create_group(file, "filtered_drag");
  h5::describe(g, "", "filtered drag analysis over the steady window (docs/model.md section 4); 0 where count is 0");
  const hsize_t nf = t.filter_cells.size(), nb = t.phi_bins.size() - 1;
  std::vector<int64_t> k(t.filter_cells.begin(), t.filter_cells.end());
  h5::dataset(g, "filter_cells", k, "cells", "filter width k (k x k x k cells, periodic box filter)");
  h5::dataset(g, "filter_size_over_dp", t.filter_size_over_dp, "1", "filter width k h over dp");
  h5::dataset(g, "phi_bins", t.phi_bins, "1", "filtered phi bin edges (bins + 1)");
  h5::dataset<double>(g, "beta", t.beta.data(), {nf, nb}, "kg/(m^3 s)",
                      "ensemble filtered drag coefficient <beta> = <phi> <K> / V_p (filters x bins)");
  h5::dataset<double>(g, "beta_over_micro", t.beta_over_micro.data(), {nf, nb}, "1",
                      "<beta> over the microscopic law at the filtered phi and slip (filters x bins)");
  h5::dataset<int64_t>(g, "count", t.count.data(), {nf, nb}, "1", "particle samples (filters x bins)");
  h5::dataset<int64_t>(g, "near_zero_slip", t.near_zero_slip.data(), {nf, nb}, "1",
                       "samples with |filtered slip_y| below 1e-6 m/s, kept in the ratio-of-sums estimate");
  h5::dataset<double>(g, "beta_over_micro_particle_mean", t.beta_over_micro_particle_mean.data(), {nf, nb}, "1",
                      "mean of the per-particle ratios <K>_i / K_micro,i over the particles whose filtered slip is "
                      "not near zero (filters x bins; the study's average; beta_over_micro is the ratio of sums)");
  h5::dataset<int64_t>(g, "particle_mean_count", t.particle_mean_count.data(), {nf, nb}, "1",
                       "particle samples in beta_over_micro_particle_mean (filters x bins)");
  h5::dataset(g, "beta_over_micro_inf", t.beta_over_micro_inf, "1",
              "linear fit of beta_over_micro in 1 / filter size, extrapolated to infinite filter size (bins); 0 "
              "with fewer than two filters holding data");
  h5::attr_int(g, "snapshots", t.snapshots);
}

void write_snapshots(hid_t file, const std::vector<Snapshot>& snaps) {
  h5::Handle root = h5::create_group(file, "snapshots");
  h5::describe(root, "", "snapshots on request (snapshot_every): particles, bridges and gas fields; see the .xmf file");
  for (size_t k = 0; k < snaps.size(); ++k) {
    const Snapshot& s = snaps[k];
    const std::string name = snapshot_name(k);
    h5::Handle g = h5::create_group(root, name);
    h5::attr_double(g, "time", s.time);
    h5::describe(g, "s", "snapshot at simulated time `time`");
    h5::dataset(g, "position", s.position, "m", "particle centres by id (N x 3)");
    h5::dataset(g, "velocity", s.velocity, "m/s", "particle velocities by id (N x 3)");
    std::vector<int64_t> ids(s.position.size());
    for (size_t i = 0; i < ids.size(); ++i) ids[i] = static_cast<int64_t>(i);
    h5::dataset(g, "id", ids, "1", "particle id");
    h5::dataset(g, "bridge_count", s.bridge_count, "1", "liquid bridges of each particle");
    h5::dataset(g, "bridge_a", s.bridge_a, "1", "first particle id of each bridge");
    h5::dataset(g, "bridge_b", s.bridge_b, "1", "second particle id of each bridge");
    h5::dataset(g, "bridge_volume", s.bridge_volume, "m^3", "liquid volume of each bridge");
    const hsize_t nz = static_cast<hsize_t>(s.cells[2]), ny = static_cast<hsize_t>(s.cells[1]),
                  nx = static_cast<hsize_t>(s.cells[0]);
    h5::dataset<double>(g, "phi", s.phi.data(), {nz, ny, nx}, "1", "solids fraction per cell (z, y, x)");
    h5::dataset<double>(g, "gas_velocity", reinterpret_cast<const double*>(s.gas_velocity.data()), {nz, ny, nx, 3},
                        "m/s", "gas velocity at cell centres (z, y, x, 3)");
    h5::dataset<double>(g, "pressure", s.pressure.data(), {nz, ny, nx}, "Pa",
                        "periodic part p' of the gas pressure (p = G.x + p') per cell (z, y, x)");
    h5::attr_double(g, "cell_size", s.cell_size);
  }
}

// ParaView reads HDF5 through an XDMF description: one temporal collection
// with, per snapshot, the particles as a polyvertex grid and the cells as a
// 3-D CoRectMesh of cell centres.
std::string xdmf_text(const std::string& h5_name, const std::vector<Snapshot>& snaps) {
  std::ostringstream x;
  x << "<?xml version=\"1.0\" ?>\n<Xdmf Version=\"3.0\">\n<Domain>\n"
    << "<Grid Name=\"particles\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (size_t k = 0; k < snaps.size(); ++k) {
    const Snapshot& s = snaps[k];
    const std::string name = snapshot_name(k);
    const std::string p = h5_name + ":/snapshots/" + name + "/";
    const size_t n = s.position.size();
    x << "<Grid Name=\"particles" << name << "\"><Time Value=\"" << s.time << "\"/>\n"
      << "<Topology TopologyType=\"Polyvertex\" NumberOfElements=\"" << n << "\"/>\n"
      << "<Geometry GeometryType=\"XYZ\"><DataItem Dimensions=\"" << n
      << " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << p << "position</DataItem></Geometry>\n"
      << "<Attribute Name=\"velocity\" AttributeType=\"Vector\" Center=\"Node\"><DataItem Dimensions=\"" << n
      << " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << p << "velocity</DataItem></Attribute>\n"
      << "<Attribute Name=\"bridge_count\" Center=\"Node\"><DataItem Dimensions=\"" << n
      << "\" NumberType=\"Int\" Precision=\"8\" Format=\"HDF\">" << p << "bridge_count</DataItem></Attribute>\n"
      << "</Grid>\n";
  }
  x << "</Grid>\n<Grid Name=\"gas\" GridType=\"Collection\" CollectionType=\"Temporal\">\n";
  for (size_t k = 0; k < snaps.size(); ++k) {
    const Snapshot& s = snaps[k];
    const std::string name = snapshot_name(k);
    const std::string p = h5_name + ":/snapshots/" + name + "/";
    const std::string dims =
        std::to_string(s.cells[2]) + " " + std::to_string(s.cells[1]) + " " + std::to_string(s.cells[0]);
    x << "<Grid Name=\"gas" << name << "\"><Time Value=\"" << s.time << "\"/>\n"
      << "<Topology TopologyType=\"3DCoRectMesh\" Dimensions=\"" << dims << "\"/>\n"
      << "<Geometry GeometryType=\"ORIGIN_DXDYDZ\"><DataItem Dimensions=\"3\" Format=\"XML\">" << 0.5 * s.cell_size
      << " " << 0.5 * s.cell_size << " " << 0.5 * s.cell_size << "</DataItem><DataItem Dimensions=\"3\" Format=\"XML\">"
      << s.cell_size << " " << s.cell_size << " " << s.cell_size << "</DataItem></Geometry>\n";
    for (const char* f : {"phi", "pressure"})
      x << "<Attribute Name=\"" << f << "\" Center=\"Node\"><DataItem Dimensions=\"" << dims
        << "\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << p << f << "</DataItem></Attribute>\n";
    x << "<Attribute Name=\"gas_velocity\" AttributeType=\"Vector\" Center=\"Node\"><DataItem Dimensions=\"" << dims
      << " 3\" NumberType=\"Float\" Precision=\"8\" Format=\"HDF\">" << p << "gas_velocity</DataItem></Attribute>\n"
      << "</Grid>\n";
  }
  x << "</Grid>\n</Domain>\n</Xdmf>\n";
  return x.str();
}

void write_summary(hid_t file, const Summary& summary) {
  h5::Handle g = h5::create_group(file, "summary");
  h5::describe(g, "", "scalar results of the run; each attribute X has X_units and X_description beside it");
  for (const auto& it : summary.items) {
    if (const auto* d = std::get_if<double>(&it.value)) h5::attr_double(g, it.name, *d);
    else if (const auto* i = std::get_if<int64_t>(&it.value)) h5::attr_int(g, it.name, *i);
    else h5::attr_string(g, it.name, std::get<std::string>(it.value));
    h5::attr_string(g, it.name + "_units", it.units);
    h5::attr_string(g, it.name + "_description", it.description);
  }
}

}  // namespace

h5::Handle h5::open_readonly(const std::string& path, const std::string& kind) {
  if (!std::filesystem::exists(path)) throw SolverError(path + ": " + kind + " file not found");
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported as exceptions, not HDF5 stack dumps
  const hid_t opened = H5Fopen(path.c_str(), H5F_ACC_RDONLY, H5P_DEFAULT);
  if (opened < 0) throw SolverError(path + ": not an HDF5 file");
  return Handle(opened, H5Fclose);
}

void h5::write_atomically(const std::string& path, const std::string& format, void (*fill)(hid_t, const void*),
                          const void* context) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  H5Eset_auto2(H5E_DEFAULT, nullptr, nullptr);  // errors are reported as exceptions, not HDF5 stack dumps
  const hid_t created = H5Fcreate(tmp.c_str(), H5F_ACC_TRUNC, H5P_DEFAULT, H5P_DEFAULT);
  if (created < 0) throw IoError("cannot create " + tmp + " (does the folder exist and is it writable?)");
  try {
    {
      h5::Handle file(created, H5Fclose);
      h5::attr_string(file, "format", format);
      h5::attr_string(file, "solver_version", solver_version());
      h5::attr_string(file, "solver_build", solver_build());
      fill(file, context);
      // HDF5 writes its cached metadata here and at the close: a failure in
      // either (a full disk) must not let the file replace a good one.
      if (H5Fflush(file, H5F_SCOPE_GLOBAL) < 0) throw IoError("cannot write " + tmp + " (flush failed)");
      if (file.close() < 0) throw IoError("cannot write " + tmp + " (close failed)");
    }
    fsync_path(tmp);
    std::error_code ec;
    std::filesystem::rename(tmp, path, ec);
    if (ec) throw IoError("cannot rename " + tmp + " to " + path + ": " + ec.message());
  } catch (const SolverError& e) {
    // The HDF5 helpers report failed calls as SolverError; while writing a
    // file they are I/O failures.
    std::remove(tmp.c_str());
    throw IoError(std::string("cannot write ") + path + ": " + e.what());
  } catch (...) {
    std::remove(tmp.c_str());
    throw;
  }
  const std::string dir = std::filesystem::path(path).parent_path().string();
  fsync_path(dir.empty() ? "." : dir);
}

namespace {

void fill_result(hid_t file, const void* context) {
  const RunResult& r = *static_cast<const RunResult*>(context);
  h5::attr_string(file, "preset", preset_name(r.scene.preset));
  write_timeseries(file, r.timeseries, r.final_state.position.size());
  write_final(file, r.final_state);
  write_summary(file, r.summary);
  if (r.has_filtered_drag) write_filtered_drag(file, r.filtered_drag);
  if (!r.snapshots.empty()) write_snapshots(file, r.snapshots);
}

}  // namespace

void write_result_file(const std::string& path, const RunResult& r) {
  h5::write_atomically(path, "wetbed-result", fill_result, &r);
  if (r.snapshots.empty()) {
    // A sidecar left by an earlier result of this name would describe
    // snapshots this file does not have.
    std::error_code ec;
    std::filesystem::remove(std::filesystem::path(path).replace_extension(".xmf"), ec);
    return;
  }
  // The XDMF sidecar beside it (RESULT.xmf), also written atomically.
  const std::filesystem::path h5_path(path);
  const std::filesystem::path xmf = std::filesystem::path(path).replace_extension(".xmf");
  const std::string tmp = xmf.string() + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream out(tmp);
    out << xdmf_text(h5_path.filename().string(), r.snapshots);
    out.flush();
    if (!out) {
      std::remove(tmp.c_str());
      throw IoError("cannot write " + tmp);
    }
  }
  fsync_path(tmp);
  std::error_code ec;
  std::filesystem::rename(tmp, xmf, ec);
  if (ec) {
    std::remove(tmp.c_str());
    throw IoError("cannot rename " + tmp + " to " + xmf.string() + ": " + ec.message());
  }
  const std::string dir = h5_path.parent_path().string();
  fsync_path(dir.empty() ? "." : dir);
}

// ---------------------------------------------------------------- reading

namespace {

bool has_link(hid_t g, const char* name) { return H5Lexists(g, name, H5P_DEFAULT) > 0; }

// A dataset of doubles or int64s as its flat row-major values ({} when absent).
template <class T>
std::vector<T> read_flat(hid_t g, const char* name) {
  if (!has_link(g, name)) return {};
  h5::Handle ds(H5Dopen2(g, name, H5P_DEFAULT), H5Dclose);
  h5::Handle space(H5Dget_space(ds), H5Sclose);
  const hssize_t n = H5Sget_simple_extent_npoints(space);
  if (n < 0) throw SolverError(std::string("HDF5: the size of dataset ") + name + " cannot be read");
  std::vector<T> v(static_cast<size_t>(n));
  if (n > 0 && H5Dread(ds, h5::native_type<T>(), H5S_ALL, H5S_ALL, H5P_DEFAULT, v.data()) < 0)
    throw SolverError(std::string("HDF5: reading dataset ") + name + " failed");
  return v;
}

std::vector<Vec3> read_vec3(hid_t g, const char* name) {
  const std::vector<double> flat = read_flat<double>(g, name);
  if (flat.size() % 3 != 0) throw SolverError(std::string("dataset ") + name + " is not N x 3");
  std::vector<Vec3> v(flat.size() / 3);
  for (size_t i = 0; i < v.size(); ++i) v[i] = Vec3{flat[3 * i], flat[3 * i + 1], flat[3 * i + 2]};
  return v;
}

herr_t collect_name(hid_t, const char* name, const H5A_info_t*, void* out) {
  static_cast<std::vector<std::string>*>(out)->push_back(name);
  return 0;
}

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

Summary read_summary(hid_t file) {
  h5::Handle g(H5Gopen2(file, "summary", H5P_DEFAULT), H5Gclose);
  std::vector<std::string> names;
  hsize_t at = 0;
  if (H5Aiterate2(g, H5_INDEX_CRT_ORDER, H5_ITER_INC, &at, collect_name, &names) < 0) {
    names.clear();
    at = 0;
    H5Aiterate2(g, H5_INDEX_NAME, H5_ITER_INC, &at, collect_name, &names);
  }
  Summary s;
  for (const std::string& name : names) {
    if (name == "units" || name == "description" || ends_with(name, "_units") || ends_with(name, "_description"))
      continue;
    h5::Handle a(H5Aopen(g, name.c_str(), H5P_DEFAULT), H5Aclose);
    h5::Handle type(H5Aget_type(a), H5Tclose);
    SummaryItem item;
    item.name = name;
    switch (H5Tget_class(type)) {
      case H5T_FLOAT: {
        double v = 0.0;
        if (H5Aread(a, H5T_NATIVE_DOUBLE, &v) < 0) throw SolverError("HDF5: reading summary " + name + " failed");
        item.value = v;
        break;
      }
      case H5T_INTEGER: {
        int64_t v = 0;
        if (H5Aread(a, H5T_NATIVE_INT64, &v) < 0) throw SolverError("HDF5: reading summary " + name + " failed");
        item.value = v;
        break;
      }
      default:
        item.value = h5::read_attr_string(g, name);
    }
    if (H5Aexists(g, (name + "_units").c_str()) > 0) item.units = h5::read_attr_string(g, name + "_units");
    if (H5Aexists(g, (name + "_description").c_str()) > 0)
      item.description = h5::read_attr_string(g, name + "_description");
    s.items.push_back(std::move(item));
  }
  return s;
}

TimeSeries read_timeseries(hid_t file) {
  h5::Handle g(H5Gopen2(file, "timeseries", H5P_DEFAULT), H5Gclose);
  TimeSeries ts;
  ts.time = read_flat<double>(g, "time");
  ts.kinetic_energy = read_flat<double>(g, "kinetic_energy");
  ts.rotational_energy = read_flat<double>(g, "rotational_energy");
  ts.elastic_energy = read_flat<double>(g, "elastic_energy");
  ts.momentum = read_vec3(g, "momentum");
  ts.contacts = read_flat<int64_t>(g, "contacts");
  ts.bridges = read_flat<int64_t>(g, "bridges");
  ts.liquid_total = read_flat<double>(g, "liquid_total");
  ts.max_overlap_over_dp = read_flat<double>(g, "max_overlap_over_dp");
  ts.slip = read_vec3(g, "slip");
  ts.slip_over_vt = read_flat<double>(g, "slip_over_vt");
  ts.gas_velocity_favre = read_vec3(g, "gas_velocity_favre");
  ts.particle_velocity_mean = read_vec3(g, "particle_velocity_mean");
  ts.granular_temperature = read_flat<double>(g, "granular_temperature");
  ts.pressure_iterations = read_flat<int64_t>(g, "pressure_iterations");
  ts.pressure_residual = read_flat<double>(g, "pressure_residual");
  ts.continuity_residual = read_flat<double>(g, "continuity_residual");
  ts.phi_clamped_cells = read_flat<int64_t>(g, "phi_clamped_cells");
  return ts;
}

ParticleSnapshot read_final(hid_t file) {
  h5::Handle g(H5Gopen2(file, "final", H5P_DEFAULT), H5Gclose);
  ParticleSnapshot f;
  f.position = read_vec3(g, "position");
  f.velocity = read_vec3(g, "velocity");
  f.angular_velocity = read_vec3(g, "angular_velocity");
  f.free_liquid = read_flat<double>(g, "free_liquid");
  return f;
}

FilteredDragTable read_filtered_drag(hid_t file) {
  h5::Handle g(H5Gopen2(file, "filtered_drag", H5P_DEFAULT), H5Gclose);
  FilteredDragTable t;
  for (int64_t k : read_flat<int64_t>(g, "filter_cells")) t.filter_cells.push_back(static_cast<int>(k));
  t.filter_size_over_dp = read_flat<double>(g, "filter_size_over_dp");
  t.phi_bins = read_flat<double>(g, "phi_bins");
  t.beta = read_flat<double>(g, "beta");
  t.beta_over_micro = read_flat<double>(g, "beta_over_micro");
  t.count = read_flat<int64_t>(g, "count");
  t.near_zero_slip = read_flat<int64_t>(g, "near_zero_slip");
  t.beta_over_micro_particle_mean = read_flat<double>(g, "beta_over_micro_particle_mean");
  t.particle_mean_count = read_flat<int64_t>(g, "particle_mean_count");
  t.beta_over_micro_inf = read_flat<double>(g, "beta_over_micro_inf");
  if (H5Aexists(g, "snapshots") > 0) {
    h5::Handle a(H5Aopen(g, "snapshots", H5P_DEFAULT), H5Aclose);
    if (H5Aread(a, H5T_NATIVE_INT64, &t.snapshots) < 0) throw SolverError("HDF5: reading snapshots failed");
  }
  return t;
}

}  // namespace

RunResult read_result_file(const std::string& path) {
  h5::Handle file = h5::open_readonly(path, "result");
  RunResult r;
  try {
    if (H5Aexists(file, "format") <= 0 || h5::read_attr_string(file, "format") != "wetbed-result")
      throw SolverError("not a wetbed result file (format attribute)");
    r.summary = read_summary(file);
    const SummaryItem* toml = r.summary.find("scene_toml");
    if (!toml || !std::holds_alternative<std::string>(toml->value))
      throw SolverError("its summary has no scene_toml");
    r.scene = parse_scene(std::get<std::string>(toml->value), path + " (its scene_toml)");
    r.timeseries = read_timeseries(file);
    if (has_link(file, "final")) r.final_state = read_final(file);
    r.has_filtered_drag = has_link(file, "filtered_drag");
    if (r.has_filtered_drag) r.filtered_drag = read_filtered_drag(file);
  } catch (const SceneError&) {
    throw;
  } catch (const SolverError& e) {
    throw SolverError(path + ": " + e.what());
  }
  return r;
}

}  // namespace wetbed

#include "wetbed/io/checkpoint.hpp"

#include <filesystem>
#include <sstream>
#include <string>
#include <vector>

#include "io/h5.hpp"

namespace wetbed {
namespace {

struct CheckpointContent {
  const std::string* scene_toml;
  const StateBlobs* state;
};

// No item is named so: item names start with a letter (dem/..., gas/...).
constexpr const char* kItemNames = ".item_names";

// Dataset names cannot hold '/', which our item names use as a separator.
std::string dataset_name(std::string s) {
  for (char& c : s)
    if (c == '/') c = ':';
  return s;
}

void fill_checkpoint(hid_t file, const void* context) {
  const auto& c = *static_cast<const CheckpointContent*>(context);
  h5::attr_string(file, "scene_toml", *c.scene_toml);
  h5::Handle g = h5::create_group(file, "state");
  h5::describe(g, "", "byte images of the solver's internal arrays; restart reads them back unchanged");
  std::string names;
  for (const auto& [name, bytes] : c.state->items) {
    names += name + "\n";
    h5::dataset<unsigned char>(g, dataset_name(name), bytes.data(), {bytes.size()}, "bytes", name);
  }
  // The item names, one per line, as a dataset: an attribute holds at most
  // 64 KiB in HDF5's default file format, which a long run's analysis
  // samples (seven items each) pass after a few simulated seconds.
  h5::dataset<unsigned char>(g, kItemNames, reinterpret_cast<const unsigned char*>(names.data()), {names.size()}, "",
                             "names of the state items, one per line, in order");
}

// A one-dimensional byte dataset of group g, whole.
std::vector<unsigned char> read_bytes(hid_t g, const std::string& dataset) {
  h5::Handle ds(H5Dopen2(g, dataset.c_str(), H5P_DEFAULT), H5Dclose);
  h5::Handle space(H5Dget_space(ds), H5Sclose);
  hsize_t n = 0;
  H5Sget_simple_extent_dims(space, &n, nullptr);
  std::vector<unsigned char> bytes(static_cast<size_t>(n));
  if (n > 0 && H5Dread(ds, H5T_NATIVE_UCHAR, H5S_ALL, H5S_ALL, H5P_DEFAULT, bytes.data()) < 0)
    throw SolverError("cannot read checkpoint dataset " + dataset);
  return bytes;
}

// The state's item names: the dataset, or (checkpoints written before
// 2026-12-17) the group's attribute `items`.
std::string item_names(hid_t g) {
  if (H5Lexists(g, kItemNames, H5P_DEFAULT) <= 0) return h5::read_attr_string(g, "items");
  const std::vector<unsigned char> bytes = read_bytes(g, kItemNames);
  return std::string(bytes.begin(), bytes.end());
}

}  // namespace

void write_checkpoint(const std::string& path, const std::string& scene_toml, const StateBlobs& state) {
  const CheckpointContent c{&scene_toml, &state};
  h5::write_atomically(path, "wetbed-checkpoint", fill_checkpoint, &c);
}

namespace {

Checkpoint read(const std::string& path, bool with_state) {
  h5::Handle file = h5::open_readonly(path, "checkpoint");
  Checkpoint cp;
  try {
    if (h5::read_attr_string(file, "format") != "wetbed-checkpoint")
      throw SolverError(path + ": not a wetbed checkpoint (format attribute differs)");
    cp.scene_toml = h5::read_attr_string(file, "scene_toml");
    cp.solver_version = h5::read_attr_string(file, "solver_version");
    if (H5Aexists(file, "solver_build") > 0) cp.solver_build = h5::read_attr_string(file, "solver_build");
    if (!with_state) return cp;
    h5::Handle g(H5Gopen2(file, "state", H5P_DEFAULT), H5Gclose);
    std::istringstream names(item_names(g));
    std::string name;
    while (std::getline(names, name)) {
      if (!name.empty()) cp.state.items.emplace_back(name, read_bytes(g, dataset_name(name)));
    }
  } catch (const SolverError& e) {
    const std::string what = e.what();
    throw SolverError(what.rfind(path, 0) == 0 ? what : path + ": damaged checkpoint (" + what + ")");
  }
  return cp;
}

}  // namespace

Checkpoint read_checkpoint(const std::string& path) { return read(path, /*with_state=*/true); }
Checkpoint read_checkpoint_header(const std::string& path) { return read(path, /*with_state=*/false); }

}  // namespace wetbed

#pragma once
// A typed SweepSpec (SubmitSweep's `spec`) as sweep-file text (sweep.hpp), so
// that a typed submission goes through exactly the parser, checks, expansion
// and store path of a submitted file, and its errors name a line and key of
// that text.
#include <string>

#include "wetbed/v1/wetbed.pb.h"

namespace wetbed::server {

// The first line of every text sweep_spec_to_toml writes (a TOML comment):
// marks a stored sweep as submitted typed, so that Sweep.sweep_toml stays "".
inline constexpr const char* kSpecTomlMarker = "# SubmitSweep spec (wetbed.v1.SweepSpec) as a sweep file\n";

// The sweep file for `spec`: name, max_attempts and priority (when set), a
// [scene] table with every Scene field that is set (by reflection over
// Scene: field name = scene key; enums as scene text by the proto's rule,
// prefix dropped, lower-case, '_' -> '-', *_UNSPECIFIED omitted; Vec3 as
// [x, y, z]; strings as TOML basic strings; reals with 17 significant digits),
// then [sweep] with mode, replicates and the axes in order (explicit values, or
// { linspace = [a, b, n] } / { logspace = [a, b, n] } from Spacing), or one
// [[sweep.points]] table per point (keys sorted) in list mode. Values are
// written as given; the sweep parser checks them. Deterministic: the same spec
// gives the same text (a repeated request_id matches).
//
// Throws SweepError (sweep.hpp) for what the text cannot carry, naming the
// field: an enum number the proto does not define, a SweepValue with nothing
// set, an axis with both values and spacing, an axis key that is a [sweep]
// setting (mode, replicates, points).
std::string sweep_spec_to_toml(const ::wetbed::v1::SweepSpec& spec);

// Whether `sweep_toml` is a text sweep_spec_to_toml wrote.
bool is_spec_toml(const std::string& sweep_toml);

}  // namespace wetbed::server

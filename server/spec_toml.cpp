#include "spec_toml.hpp"

#include <google/protobuf/descriptor.h>
#include <google/protobuf/message.h>

#include <algorithm>
#include <cctype>
#include <cstdio>
#include <stdexcept>
#include <vector>

#include "sweep.hpp"

namespace wetbed::server {
namespace {

namespace gp = ::google::protobuf;
namespace pb = ::wetbed::v1;

// A real as the scene's canonical text writes it: 17 significant digits,
// always a TOML float (inf and nan as TOML spells them).
std::string real_text(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  std::string s = buf;
  if (s.find_first_of(".eEn") == std::string::npos) s += ".0";
  return s;
}

// A TOML basic string: quote, backslash and control characters escaped.
std::string toml_string(const std::string& s) {
  std::string out = "\"";
  for (const char ch : s) {
    const auto c = static_cast<unsigned char>(ch);
    switch (c) {
      case '"': out += "\\\""; break;
      case '\\': out += "\\\\"; break;
      case '\b': out += "\\b"; break;
      case '\t': out += "\\t"; break;
      case '\n': out += "\\n"; break;
      case '\f': out += "\\f"; break;
      case '\r': out += "\\r"; break;
      default:
        if (c < 0x20 || c == 0x7f) {
          char buf[8];
          std::snprintf(buf, sizeof buf, "\\u%04X", static_cast<unsigned>(c));
          out += buf;
        } else {
          out += ch;
        }
    }
  }
  return out + "\"";
}

// A key: bare when TOML allows it, else quoted.
std::string toml_key(const std::string& k) {
  const bool bare = !k.empty() && std::all_of(k.begin(), k.end(), [](char ch) {
    const auto c = static_cast<unsigned char>(ch);
    return std::isalnum(c) || c == '_' || c == '-';
  });
  return bare ? k : toml_string(k);
}

std::string vec_text(double x, double y, double z) {
  return "[" + real_text(x) + ", " + real_text(y) + ", " + real_text(z) + "]";
}

bool ends_with(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() && s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

// The enum's common prefix: its zero value's name without "UNSPECIFIED"
// ("DRAG_LAW_UNSPECIFIED" -> "DRAG_LAW_"); "" if it has none.
std::string enum_prefix(const gp::EnumDescriptor* e) {
  const gp::EnumValueDescriptor* zero = e->FindValueByNumber(0);
  if (!zero || !ends_with(zero->name(), "UNSPECIFIED")) return "";
  return zero->name().substr(0, zero->name().size() - std::string("UNSPECIFIED").size());
}

bool is_unspecified(const gp::EnumValueDescriptor* v) { return v->number() == 0 && ends_with(v->name(), "UNSPECIFIED"); }

// The enum value by number; SweepError naming `field` for a number the proto
// does not define (proto3 enums are open).
const gp::EnumValueDescriptor* enum_value(const gp::EnumDescriptor* e, int number, const std::string& field) {
  if (const gp::EnumValueDescriptor* v = e->FindValueByNumber(number)) return v;
  std::string known;
  for (int i = 0; i < e->value_count(); ++i)
    if (!is_unspecified(e->value(i)))
      known += (known.empty() ? "" : ", ") + e->value(i)->name() + " = " + std::to_string(e->value(i)->number());
  throw SweepError(field + " = " + std::to_string(number) + " is not a value of " + e->full_name() + " (" + known +
                   ")");
}

// The proto's rule for scene enums: prefix dropped, lower-case, '_' -> '-'
// (PRESET_BINARY_COLLISION -> "binary-collision").
std::string scene_enum_text(const gp::EnumValueDescriptor* v) {
  const std::string prefix = enum_prefix(v->type());
  std::string name = v->name();
  if (!prefix.empty() && name.compare(0, prefix.size(), prefix) == 0) name = name.substr(prefix.size());
  for (char& c : name) c = c == '_' ? '-' : static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return name;
}

// "key = value" lines of every Scene field that is set, in field-number order
// (reflection: every key of Scene is covered, with no list to keep in step).
std::string scene_lines(const pb::Scene& scene) {
  using FD = gp::FieldDescriptor;
  const gp::Reflection* r = scene.GetReflection();
  std::vector<const FD*> fields;
  r->ListFields(scene, &fields);  // set fields (presence, or non-default without it), by number
  std::string out;
  for (const FD* f : fields) {
    const std::string field = "spec.base." + f->name();
    if (f->is_repeated())
      throw std::logic_error(field + ": repeated Scene fields have no sweep-file form");
    std::string value;
    switch (f->cpp_type()) {
      case FD::CPPTYPE_DOUBLE: value = real_text(r->GetDouble(scene, f)); break;
      case FD::CPPTYPE_FLOAT: value = real_text(r->GetFloat(scene, f)); break;
      case FD::CPPTYPE_INT64: value = std::to_string(r->GetInt64(scene, f)); break;
      case FD::CPPTYPE_INT32: value = std::to_string(r->GetInt32(scene, f)); break;
      case FD::CPPTYPE_UINT64: value = std::to_string(r->GetUInt64(scene, f)); break;
      case FD::CPPTYPE_UINT32: value = std::to_string(r->GetUInt32(scene, f)); break;
      case FD::CPPTYPE_BOOL: value = r->GetBool(scene, f) ? "true" : "false"; break;
      case FD::CPPTYPE_STRING: value = toml_string(r->GetString(scene, f)); break;
      case FD::CPPTYPE_ENUM: {
        const gp::EnumValueDescriptor* v = enum_value(f->enum_type(), r->GetEnumValue(scene, f), field);
        if (is_unspecified(v)) continue;  // "not given": the scene's default applies
        value = toml_string(scene_enum_text(v));
        break;
      }
      case FD::CPPTYPE_MESSAGE: {
        if (f->message_type() != pb::Vec3::descriptor())
          throw std::logic_error(field + ": Scene message fields other than Vec3 have no sweep-file form");
        const auto& v = static_cast<const pb::Vec3&>(r->GetMessage(scene, f));
        value = vec_text(v.x(), v.y(), v.z());
        break;
      }
    }
    out += toml_key(f->name()) + " = " + value + "\n";
  }
  return out;
}

std::string value_text(const pb::SweepValue& v, const std::string& field) {
  switch (v.kind_case()) {
    case pb::SweepValue::kDoubleValue: return real_text(v.double_value());
    case pb::SweepValue::kInt64Value: return std::to_string(v.int64_value());
    case pb::SweepValue::kStringValue: return toml_string(v.string_value());
    case pb::SweepValue::kBoolValue: return v.bool_value() ? "true" : "false";
    case pb::SweepValue::kVectorValue:
      return vec_text(v.vector_value().x(), v.vector_value().y(), v.vector_value().z());
    case pb::SweepValue::KIND_NOT_SET: break;
  }
  throw SweepError(field + " has no value: set one of double_value, int64_value, string_value, bool_value, "
                           "vector_value");
}

std::string mode_text(const pb::SweepSpec& spec) {
  const auto* v = enum_value(pb::SweepSpec::Mode_descriptor(), spec.mode(), "spec.mode");
  switch (v->number()) {
    case pb::SweepSpec::CARTESIAN: return "cartesian";
    case pb::SweepSpec::ZIP: return "zip";
    case pb::SweepSpec::LIST: return "list";
    default: return "";
  }
}

std::string axis_line(const pb::SweepAxis& a, int i) {
  const std::string field = "spec.axes[" + std::to_string(i) + "]";
  const std::string what = field + " (axis '" + a.key() + "')";
  if (a.key() == "mode" || a.key() == "replicates" || a.key() == "points")
    throw SweepError(field + ".key = '" + a.key() + "' is not a scene key: it cannot be a sweep axis");
  std::string value;
  if (a.has_spacing()) {
    if (a.values_size() > 0) throw SweepError(what + ": give either values or spacing, not both");
    const pb::Spacing& s = a.spacing();
    const auto* kind = enum_value(pb::Spacing::Kind_descriptor(), s.kind(), field + ".spacing.kind");
    const char* fn = kind->number() == pb::Spacing::LOG10 ? "logspace" : "linspace";
    value = std::string("{ ") + fn + " = [" + real_text(s.start()) + ", " + real_text(s.stop()) + ", " +
            std::to_string(s.count()) + "] }";
  } else {
    value = "[";
    for (int k = 0; k < a.values_size(); ++k)
      value += (k ? ", " : "") + value_text(a.values(k), field + ".values[" + std::to_string(k) + "]");
    value += "]";
  }
  return toml_key(a.key()) + " = " + value + "\n";
}

// One [[sweep.points]] table, keys sorted (a map has no order of its own).
std::string point_table(const pb::SweepPoint& p, int i) {
  std::vector<std::string> keys;
  for (const auto& [key, value] : p.values()) keys.push_back(key);
  std::sort(keys.begin(), keys.end());
  std::string out = "[[sweep.points]]\n";
  for (const std::string& key : keys)
    out += toml_key(key) + " = " +
           value_text(p.values().at(key), "spec.points[" + std::to_string(i) + "].values['" + key + "']") + "\n";
  return out;
}

}  // namespace

std::string sweep_spec_to_toml(const pb::SweepSpec& spec) {
  std::string out = kSpecTomlMarker;
  out += "name = " + toml_string(spec.name()) + "\n";
  if (spec.has_max_attempts()) out += "max_attempts = " + std::to_string(spec.max_attempts()) + "\n";
  if (spec.has_priority()) out += "priority = " + std::to_string(spec.priority()) + "\n";
  if (spec.has_checkpoint_every()) out += "checkpoint_every = " + real_text(spec.checkpoint_every()) + "\n";
  if (spec.has_reuse()) out += std::string("reuse = ") + (spec.reuse() ? "true" : "false") + "\n";
  if (spec.has_start_from()) out += "start_from = " + toml_string(spec.start_from()) + "\n";
  out += "[scene]\n" + scene_lines(spec.base());
  out += "[sweep]\n";
  if (const std::string mode = mode_text(spec); !mode.empty()) out += "mode = " + toml_string(mode) + "\n";
  if (spec.has_replicates()) out += "replicates = " + std::to_string(spec.replicates()) + "\n";
  for (int i = 0; i < spec.axes_size(); ++i) out += axis_line(spec.axes(i), i);
  for (int i = 0; i < spec.points_size(); ++i) out += point_table(spec.points(i), i);
  return out;
}

bool is_spec_toml(const std::string& sweep_toml) {
  const std::string marker = kSpecTomlMarker;
  return sweep_toml.compare(0, marker.size(), marker) == 0;
}

}  // namespace wetbed::server

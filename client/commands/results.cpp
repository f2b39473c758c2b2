// `wetbed results`: one row per job, or the replicates of each point combined.
#include <algorithm>
#include <cmath>
#include <iostream>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "client.hpp"
#include "commands.hpp"
#include "format.hpp"
#include "json.hpp"

namespace wetbed::client {

namespace {

// ---- results -----------------------------------------------------------------

const CommandSpec kResults{"results", "SWEEP [--format table|csv|json] [--group]", {"--format"}, {"--group"}, 1, 1,
                           "needs a sweep name"};

// The summary numbers worth a column, in this order, when any job has them.
const char* kPreferred[] = {"slip_over_vt_mean", "slip_over_vt_std", "slip_over_vt_sem", "steady", "Z_mean", "Z_std",
                            "agglomerate_mean_size", "agglomerate_weighted_size", "domain_limited", "v_t",
                            "restitution", "contact_time_s", "Z_final", "t_end_s", "wall_seconds"};

bool ends_with(const std::string& s, const std::string& tail) {
  return s.size() >= tail.size() && s.compare(s.size() - tail.size(), tail.size(), tail) == 0;
}

bool is_number(const pb::SweepValue& v) {
  return v.kind_case() == pb::SweepValue::kDoubleValue || v.kind_case() == pb::SweepValue::kInt64Value;
}

// A job's summary value `key`, or nothing: when the job has none, and for an
// error of the mean (`_sem`) of a run that found no steady state, whose
// summary holds 0 in its place, not a measured error.
std::optional<double> result_number(const pb::Job& j, const std::string& key) {
  const auto& numbers = j.result().numbers();
  const auto it = numbers.find(key);
  if (it == numbers.end()) return std::nullopt;
  if (ends_with(key, "_sem")) {
    const auto steady = numbers.find("steady");
    if (steady != numbers.end() && steady->second == 0.0) return std::nullopt;
  }
  return it->second;
}

// The columns of a results table: the swept keys in the sweep's axis
// order, then the jobs' other point keys ("seed") sorted (numeric: every
// job's value is a number); the preferred summary numbers that any job has.
struct ResultColumns {
  std::vector<std::string> axes, numbers;
  std::set<std::string> numeric_axes;
};

ResultColumns result_columns(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  ResultColumns c;
  std::set<std::string> seen, not_numeric, present;
  for (const auto& j : jobs) {
    for (const auto& [k, v] : j.point()) {
      seen.insert(k);
      if (!is_number(v)) not_numeric.insert(k);
    }
    for (const auto& kv : j.result().numbers()) present.insert(kv.first);
  }
  for (const auto& k : axis_keys)
    if (seen.erase(k)) c.axes.push_back(k);
  c.axes.insert(c.axes.end(), seen.begin(), seen.end());  // a std::set: sorted
  for (const auto& k : c.axes)
    if (!not_numeric.count(k)) c.numeric_axes.insert(k);
  for (const char* k : kPreferred)
    if (present.count(k)) c.numbers.push_back(k);
  return c;
}

// Replicates of one point: the jobs whose points are equal but for "seed"
// (or "branch_seed": the replicates of a branch).
struct ReplicateGroup {
  std::map<std::string, pb::SweepValue> point;  // without "seed" and "branch_seed"
  std::vector<const pb::Job*> jobs;
};

std::vector<ReplicateGroup> group_replicates(const std::vector<pb::Job>& jobs) {
  std::vector<ReplicateGroup> groups;
  std::map<std::string, size_t> index;  // the point as text -> its group
  for (const auto& j : jobs) {
    std::map<std::string, pb::SweepValue> point;
    std::string key;
    for (const auto& [k, v] : j.point()) {
      if (k == "seed" || k == "branch_seed") continue;
      point[k] = v;
    }
    for (const auto& [k, v] : point) key += k + "=" + value_exact(v) + "\n";
    const auto [it, added] = index.emplace(key, groups.size());
    if (added) groups.push_back({point, {}});
    groups[it->second].jobs.push_back(&j);
  }
  return groups;
}

// The summary numbers a group combines: the preferred ones but the per-run
// errors (_std, _sem), which do not average.
std::vector<std::string> grouped_numbers(const ResultColumns& c) {
  std::vector<std::string> out;
  for (const auto& k : c.numbers)
    if (!ends_with(k, "_std") && !ends_with(k, "_sem")) out.push_back(k);
  return out;
}

// One grouped row's statistics: per quantity, over the group's succeeded jobs.
struct GroupRow {
  const ReplicateGroup* group = nullptr;
  int64_t succeeded = 0;
  std::vector<wetbed::client::ReplicateStats> stats;  // one per grouped number
};

std::vector<GroupRow> group_rows(const std::vector<ReplicateGroup>& groups, const std::vector<std::string>& numbers) {
  std::vector<GroupRow> rows;
  for (const auto& g : groups) {
    GroupRow r;
    r.group = &g;
    for (const pb::Job* j : g.jobs) r.succeeded += j->state() == pb::Job::SUCCEEDED;
    for (const auto& k : numbers) {
      std::vector<double> values;
      for (const pb::Job* j : g.jobs)
        if (j->state() == pb::Job::SUCCEEDED)
          if (const auto v = result_number(*j, k)) values.push_back(*v);
      r.stats.push_back(wetbed::client::combine_replicates(values));
    }
    rows.push_back(std::move(r));
  }
  return rows;
}

bool has_replicates(const std::vector<ReplicateGroup>& groups) {
  return std::any_of(groups.begin(), groups.end(), [](const ReplicateGroup& g) { return g.jobs.size() > 1; });
}

std::string axis_cell(const std::map<std::string, pb::SweepValue>& point, const std::string& k, bool exact) {
  const auto it = point.find(k);
  if (it == point.end()) return "";
  return exact ? value_exact(it->second) : value_text(it->second);
}

std::string axis_cell(const pb::Job& j, const std::string& k, bool exact) {
  const auto it = j.point().find(k);
  if (it == j.point().end()) return "";
  return exact ? value_exact(it->second) : value_text(it->second);
}

std::vector<std::string> axes_without_seed(const ResultColumns& c) {
  std::vector<std::string> out;
  for (const auto& k : c.axes)
    if (k != "seed" && k != "branch_seed") out.push_back(k);
  return out;
}

// The grouped view's columns: the point, "replicates" (succeeded jobs
// combined), "jobs" (all of the point), then per quantity its mean and
// standard error across replicates (QUANTITY_se).
std::vector<std::string> group_headers(const ResultColumns& c, const std::vector<std::string>& numbers) {
  std::vector<std::string> h = axes_without_seed(c);
  h.push_back("replicates");
  h.push_back("jobs");
  for (const auto& k : numbers) {
    h.push_back(k);
    h.push_back(k + "_se");
  }
  return h;
}

// One grouped row's cells after the point; `number` formats a finite value
// (NaN, a missing error, is an empty cell).
template <class Format>
std::vector<std::string> group_cells(const GroupRow& r, const ResultColumns& c, bool exact, Format number) {
  std::vector<std::string> cells;
  for (const auto& k : axes_without_seed(c)) cells.push_back(axis_cell(r.group->point, k, exact));
  cells.push_back(std::to_string(r.succeeded));
  cells.push_back(std::to_string(r.group->jobs.size()));
  for (const auto& s : r.stats) {
    cells.push_back(std::isnan(s.mean) ? "" : number(s.mean));
    cells.push_back(std::isnan(s.standard_error) ? "" : number(s.standard_error));
  }
  return cells;
}

std::string grouped_table(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const std::vector<std::string> headers = group_headers(c, numbers);
  const std::vector<std::string> axes = axes_without_seed(c);
  TextTable t;
  for (size_t i = 0; i < headers.size(); ++i) {
    const bool text_axis = i < axes.size() && !c.numeric_axes.count(axes[i]);
    t.add_column(headers[i], text_axis ? TextTable::Align::left : TextTable::Align::right);
  }
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  for (const auto& r : group_rows(groups, numbers))
    t.add_row(group_cells(r, c, false, [](double x) { return table_number(x); }));
  return t.render();
}

void print_grouped_csv(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const auto line = [](const std::vector<std::string>& cells) {
    std::string out;
    for (size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + csv_field(cells[i]);
    std::cout << out << "\n";
  };
  line(group_headers(c, numbers));
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  for (const auto& r : group_rows(groups, numbers))
    line(group_cells(r, c, true, [](double x) { return shortest(x); }));
}

void print_grouped_json(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const std::vector<std::string> numbers = grouped_numbers(c);
  const std::vector<ReplicateGroup> groups = group_replicates(jobs);  // rows point into it
  const std::vector<GroupRow> rows = group_rows(groups, numbers);
  std::cout << "[";
  for (size_t i = 0; i < rows.size(); ++i) {
    const GroupRow& r = rows[i];
    JsonObject o;
    for (const auto& [k, v] : r.group->point) o.raw(k, json_value(v));  // a std::map: sorted
    Json names = Json::array();
    for (const pb::Job* j : r.group->jobs) names.push_back(j->name());
    o.integer("replicates", r.succeeded).raw("jobs", names);
    for (size_t q = 0; q < numbers.size(); ++q)
      o.raw(numbers[q], optional_json(!std::isnan(r.stats[q].mean), r.stats[q].mean))
          .raw(numbers[q] + "_se", optional_json(!std::isnan(r.stats[q].standard_error), r.stats[q].standard_error));
    std::cout << (i ? ",\n " : "\n ") << o.text();
  }
  std::cout << "\n]\n";
}

void print_results_json(const std::vector<pb::Job>& jobs) {
  std::cout << "[";
  for (size_t r = 0; r < jobs.size(); ++r) {
    const auto& j = jobs[r];
    // Keys sorted within the point and within the numbers: a protobuf map's
    // order is unspecified and may change from run to run.
    JsonObject o;
    o.str("job", j.name()).str("state", state_name(j.state()));
    const Json point = json_map(j.point(), [](const pb::SweepValue& v) { return json_value(v); });
    for (const auto& [k, v] : point.items()) o.raw(k, v);
    std::vector<std::string> keys;
    for (const auto& kv : j.result().numbers()) keys.push_back(kv.first);
    std::sort(keys.begin(), keys.end());
    for (const auto& k : keys) {
      const std::optional<double> v = result_number(j, k);
      o.raw(k, v ? json_number(*v) : Json());
    }
    if (!j.failure_reason().empty()) o.str("failure_reason", j.failure_reason());
    std::cout << (r ? ",\n " : "\n ") << o.text();
  }
  std::cout << "\n]\n";
}

bool any_failure_reason(const std::vector<pb::Job>& jobs) {
  return std::any_of(jobs.begin(), jobs.end(), [](const pb::Job& j) { return !j.failure_reason().empty(); });
}

void print_results_csv(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  const bool reasons = any_failure_reason(jobs);
  std::vector<std::string> header = {"job", "state"};
  header.insert(header.end(), c.axes.begin(), c.axes.end());
  header.insert(header.end(), c.numbers.begin(), c.numbers.end());
  if (reasons) header.push_back("failure_reason");
  const auto line = [](const std::vector<std::string>& cells) {
    std::string out;
    for (size_t i = 0; i < cells.size(); ++i) out += (i ? "," : "") + csv_field(cells[i]);
    std::cout << out << "\n";
  };
  line(header);
  for (const auto& j : jobs) {
    std::vector<std::string> cells = {j.name(), state_name(j.state())};
    for (const auto& k : c.axes) cells.push_back(axis_cell(j, k, true));
    for (const auto& k : c.numbers) {
      const std::optional<double> v = result_number(j, k);
      cells.push_back(v ? shortest(*v) : "");
    }
    if (reasons) cells.push_back(j.failure_reason());
    line(cells);
  }
}

// The table: one row per job; then why failed and cancelled jobs ended;
// then, when a point has replicates, the replicates combined.
void print_results_table(const std::vector<pb::Job>& jobs, const std::vector<std::string>& axis_keys) {
  const ResultColumns c = result_columns(jobs, axis_keys);
  TextTable t;
  t.add_column("job");
  t.add_column("state");
  for (const auto& k : c.axes)
    t.add_column(k, c.numeric_axes.count(k) ? TextTable::Align::right : TextTable::Align::left);
  for (const auto& k : c.numbers) t.add_column(k, TextTable::Align::right);
  for (const auto& j : jobs) {
    std::vector<std::string> cells = {j.name(), state_word(j.state())};
    for (const auto& k : c.axes) cells.push_back(axis_cell(j, k, false));
    for (const auto& k : c.numbers) {
      const std::optional<double> v = result_number(j, k);
      cells.push_back(v ? table_number(*v) : "");
    }
    t.add_row(std::move(cells));
  }
  std::cout << t.render();
  if (any_failure_reason(jobs)) {
    std::cout << "\n";
    for (const auto& j : jobs)
      if (!j.failure_reason().empty())
        std::cout << j.name() << "  " << state_word(j.state()) << ": " << one_line(j.failure_reason()) << "\n";
  }
  if (has_replicates(group_replicates(jobs)))
    std::cout << "\nreplicates combined (mean over a point's succeeded jobs, _se: standard error across them):\n"
              << grouped_table(jobs, axis_keys);
}

}  // namespace

int cmd_results(const Cli& c, const std::vector<std::string>& a) {
  const auto p = parse_command(kResults, a);
  if (!p) return 2;
  const bool json = json_output(c, *p);
  const std::string format = p->value("--format", json ? "json" : "table");
  if (format != "table" && format != "csv" && format != "json")
    return usage_error(kResults, "--format = '" + format + "': must be table, csv or json");
  if (json && format != "json")
    return usage_error(kResults, "--json and --format " + format + " conflict: give one of them");
  std::vector<pb::Job> jobs;
  const grpc::Status st = all_jobs(c, sweep_name(p->positionals[0]), jobs, pb::JOB_VIEW_FULL);
  if (!st.ok()) return exit_for(st);
  pb::GetSweepRequest req;
  req.set_name(sweep_name(p->positionals[0]));
  pb::Sweep sweep;
  grpc::ClientContext ctx;
  c.context(ctx);
  if (const grpc::Status ss = c.stub->GetSweep(&ctx, req, &sweep); !ss.ok()) return exit_for(ss);
  const std::vector<std::string> axes(sweep.axis_keys().begin(), sweep.axis_keys().end());
  const bool grouped = p->has("--group");
  if (format == "json") grouped ? print_grouped_json(jobs, axes) : print_results_json(jobs);
  else if (format == "csv") grouped ? print_grouped_csv(jobs, axes) : print_results_csv(jobs, axes);
  else if (grouped) std::cout << grouped_table(jobs, axes);
  else print_results_table(jobs, axes);
  return 0;
}

}  // namespace wetbed::client

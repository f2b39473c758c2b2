// The client's text formatting (client/format.hpp): display widths of UTF-8
// text, tables whose columns line up, CSV fields, number forms, counts,
// state words and replicate statistics.
#include <gtest/gtest.h>

#include <cmath>
#include <sstream>

#include "format.hpp"
#include "plot_axis.hpp"

using namespace wetbed::client;

namespace {

std::vector<std::string> lines_of(const std::string& text) {
  std::vector<std::string> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) out.push_back(line);
  return out;
}

// Display column at which the byte offset `at` of `line` starts.
size_t column_at(const std::string& line, size_t at) { return display_width(line.substr(0, at)); }

}  // namespace

TEST(DisplayWidth, CountsColumnsNotBytes) {
  EXPECT_EQ(display_width("abc"), 3u);
  EXPECT_EQ(display_width("D\xC3\xBCse"), 4u);              // "Düse": ü is 2 bytes, 1 column
  EXPECT_EQ(display_width("\xE6\xB5\x81\xE5\x8B\x95"), 4u);  // "流動": 2 wide characters
  EXPECT_EQ(display_width("e\xCC\x81"), 1u);                 // e + combining acute accent
  EXPECT_EQ(display_width("\xF0\x9F\x98\x80"), 2u);          // an emoji
  EXPECT_EQ(display_width("a\xFF" "b"), 3u);                 // an invalid byte counts one
}

TEST(DisplayWidth, PadsToTheSameColumns) {
  EXPECT_EQ(pad_right("D\xC3\xBCse", 6), "D\xC3\xBCse  ");
  EXPECT_EQ(pad_left("\xE6\xB5\x81", 4), "  \xE6\xB5\x81");
  EXPECT_EQ(pad_right("toolong", 3), "toolong");
  EXPECT_EQ(display_width(pad_right("\xE6\xB5\x81\xE5\x8B\x95", 10)), 10u);
}

TEST(DisplayWidth, TruncatesByColumnsWithAnEllipsis) {
  EXPECT_EQ(truncate_to_width("abcdef", 6), "abcdef");
  EXPECT_EQ(truncate_to_width("abcdef", 4), "abc\xE2\x80\xA6");
  // A wide character that does not fit before the ellipsis is left out whole.
  const std::string cut = truncate_to_width("a\xE6\xB5\x81\xE5\x8B\x95", 4);
  EXPECT_EQ(cut, "a\xE6\xB5\x81\xE2\x80\xA6");
  EXPECT_LE(display_width(cut), 4u);
}

TEST(TextTable, ColumnsLineUpWithWideAndUnicodeValues) {
  TextTable t;
  t.add_column("job");
  t.add_column("name");
  t.add_column("value", TextTable::Align::right);
  t.add_row({"sweeps/1/jobs/0", "D\xC3\xBCse", "0.5"});
  t.add_row({"sweeps/1/jobs/10", "\xE6\xB5\x81\xE5\x8B\x95\xE5\xB1\xA4", "12.25"});
  t.add_row({"sweeps/1/jobs/2", "a-rather-long-name-for-a-column", "1e-07"});
  const auto lines = lines_of(t.render());
  ASSERT_EQ(lines.size(), 4u);
  // Every value of the "name" column starts where its header does, and every
  // right-aligned value ends where its header ends.
  const size_t name_col = column_at(lines[0], lines[0].find("name"));
  const size_t value_end = display_width(lines[0]);
  for (size_t r = 1; r < lines.size(); ++r) {
    const std::string& line = lines[r];
    const size_t name_at = line.find("  ") + 2;
    EXPECT_EQ(column_at(line, line.find_first_not_of(' ', name_at)), name_col) << line;
    EXPECT_EQ(display_width(line), value_end) << line;
  }
  EXPECT_EQ(lines[0].back(), 'e');  // no trailing spaces
}

TEST(TextTable, RefusesARowOfTheWrongSize) {
  TextTable t;
  t.add_column("a");
  EXPECT_THROW(t.add_row({"1", "2"}), std::invalid_argument);
}

TEST(Csv, QuotesOnlyWhatNeedsIt) {
  EXPECT_EQ(csv_field("plain"), "plain");
  EXPECT_EQ(csv_field("a,b"), "\"a,b\"");
  EXPECT_EQ(csv_field("say \"hi\""), "\"say \"\"hi\"\"\"");
  EXPECT_EQ(csv_field("two\nlines"), "\"two\nlines\"");
  EXPECT_EQ(csv_field(""), "");
}

TEST(Numbers, ShortestReadsBackExactly) {
  EXPECT_EQ(shortest(0.1), "0.1");
  EXPECT_EQ(shortest(3e-07), "3e-07");
  EXPECT_EQ(shortest(42.0), "42");
  const double x = 0.1 + 0.2;
  EXPECT_EQ(std::stod(shortest(x)), x);
  EXPECT_EQ(shortest(x), "0.30000000000000004");
  EXPECT_EQ(table_number(x), "0.3");
  EXPECT_EQ(table_number(0.123456789), "0.123457");
}

TEST(Words, CountsAndStates) {
  EXPECT_EQ(count_noun(1, "job"), "1 job");
  EXPECT_EQ(count_noun(0, "job"), "0 jobs");
  EXPECT_EQ(count_noun(2, "job"), "2 jobs");
  EXPECT_EQ(enum_word("SUCCEEDED"), "succeeded");
  EXPECT_EQ(enum_word("ATTEMPT_OUTCOME_LEASE_EXPIRED", "ATTEMPT_OUTCOME_"), "lease expired");
  EXPECT_EQ(enum_word("JOB_STATE_SUCCEEDED", "JOB_STATE_"), "succeeded");
}

TEST(Replicates, MeanOfMeansAndStandardErrorAcross) {
  const ReplicateStats s = combine_replicates({1.0, 2.0, 3.0, 6.0});
  EXPECT_EQ(s.count, 4u);
  EXPECT_DOUBLE_EQ(s.mean, 3.0);
  // Sample standard deviation sqrt(14/3), over sqrt(4).
  EXPECT_NEAR(s.standard_error, std::sqrt(14.0 / 3.0) / 2.0, 1e-15);
  const ReplicateStats one = combine_replicates({0.5});
  EXPECT_EQ(one.count, 1u);
  EXPECT_EQ(one.mean, 0.5);
  EXPECT_TRUE(std::isnan(one.standard_error));
  const ReplicateStats with_nan = combine_replicates({1.0, std::nan(""), 3.0});
  EXPECT_EQ(with_nan.count, 2u);
  EXPECT_DOUBLE_EQ(with_nan.mean, 2.0);
  EXPECT_TRUE(std::isnan(combine_replicates({}).mean));
}

// plot --x (client/plot_axis.hpp): a product of powers of swept keys.
TEST(PlotAxis, ProductsQuotientsAndPowersOfKeys) {
  std::string error;
  const auto f = parse_axis("Bo*Lambda^0.25 / phi^(-1.5e0)", error);
  ASSERT_TRUE(f) << error;
  ASSERT_EQ(f->size(), 3u);
  EXPECT_EQ((*f)[0].key, "Bo");
  EXPECT_EQ((*f)[0].power, 1.0);
  EXPECT_FALSE((*f)[0].divide);
  EXPECT_EQ((*f)[1].key, "Lambda");
  EXPECT_EQ((*f)[1].power, 0.25);
  EXPECT_EQ((*f)[2].key, "phi");
  EXPECT_EQ((*f)[2].power, -1.5);
  EXPECT_TRUE((*f)[2].divide);
  // A space multiplies.
  const auto g = parse_axis("Bo Lambda^2", error);
  ASSERT_TRUE(g) << error;
  ASSERT_EQ(g->size(), 2u);
  EXPECT_FALSE((*g)[1].divide);
  EXPECT_EQ((*g)[1].power, 2.0);
}

TEST(PlotAxis, ErrorsSayWhatIsWrongWhere) {
  std::string error;
  EXPECT_FALSE(parse_axis("normal_speed^*2", error));
  EXPECT_EQ(error, "expected a number after '^' at character 14 ('*2')");
  EXPECT_FALSE(parse_axis("Bo*", error));
  EXPECT_EQ(error, "expected a swept key at the end");
  EXPECT_FALSE(parse_axis("Bo^(2", error));
  EXPECT_EQ(error, "expected ')' at the end");
  EXPECT_FALSE(parse_axis("Bo^1e999", error));
  EXPECT_EQ(error, "the exponent is out of range at character 4 ('1e999')");
}

TEST(ParseDouble, TheWholeWordMustBeTheNumber) {
  EXPECT_EQ(parse_double("0.5"), 0.5);
  EXPECT_EQ(parse_double("-1e-3"), -1e-3);
  EXPECT_FALSE(parse_double(""));
  EXPECT_FALSE(parse_double("2s"));
  EXPECT_FALSE(parse_double("1e999"));
}

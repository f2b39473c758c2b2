#pragma once
// Summary pieces shared by the DEM-only and the coupled run loops.
#include "wetbed/run.hpp"

namespace wetbed {

void record_common(Summary& s, const Scene& sc, const DemEngine& e, double wall, const std::string& stop);
void record_end_state(Summary& s, const TimeSeries& ts, double n);

}  // namespace wetbed

#pragma once
// The summary entries of a coupled run beyond every run's (RunSkeleton::
// record), in the order the result file lists them. The statistics behind
// them are analysis/'s (averaging_window.hpp, agglomerates.hpp); these say
// what each number is.
#include "wetbed/analysis/agglomerates.hpp"
#include "wetbed/analysis/averaging_window.hpp"
#include "wetbed/coupling/cfd_dem.hpp"
#include "wetbed/run/run.hpp"

namespace wetbed {

// v_t, the last slip, the solids fraction, the grid and the step counts.
void record_gas_run(Summary& s, const CfdDem& sim, const CfdDemSettings& cs, const TimeSeries& ts, double v_t);
// Where the wall time went, by part and phase (this process).
void record_phase_seconds(Summary& s, const CfdDem& sim);
// The averaging window: its start, slip / v_t and Z over it, the SEM and the trend.
void record_averaging_window(Summary& s, const AveragingWindow& w);
void record_agglomerates(Summary& s, const AgglomerateWindow& a);
// The pressure solver's iterations and the phi_max clamp over the samples.
void record_gas_solver(Summary& s, const TimeSeries& ts);

}  // namespace wetbed

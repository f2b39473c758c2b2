#include "help.hpp"

#include <map>

namespace wetbed::client {

namespace {

const char* kCommon = R"HELP(
Global options (before the command): --server ADDR, --token TOKEN | --token-file FILE,
--tls-ca FILE, --json. Without a token (--token, --token-file or $WETBED_TOKEN) the command
stops before it calls the server (exit 5). `wetbed --help` lists every command and exit code.
)HELP";

const std::map<std::string, std::string>& helps() {
  static const std::map<std::string, std::string> h = {
      {"submit", R"HELP(usage: wetbed submit SWEEP.toml [--request-id ID] [--no-reuse]

Submits a sweep file; the first word of the output is the sweep's name (sweeps/N), then its
job count. The request id defaults to the file's SHA-256, so submitting an unchanged file again
prints the old sweep "(already submitted)"; --request-id NEW_ID makes a new sweep of it.

A job whose scene_hash (the scene with every default filled in, plus the solver version)
matches a succeeded job's takes that job's result without running ("reused from" in wetbed
status), and one without a checkpoint of its own starts from a same-hash job's checkpoint.
--no-reuse (or reuse = false at the top of the sweep file) runs every job from t = 0; its
default request id is the file's SHA-256 followed by "-no-reuse".

Exit codes: 0 submitted, 2 usage (the file cannot be read), 3 refused by the server (the
message names the line and key), 5 cannot reach the server or the token was refused.
)HELP"},
      {"status", R"HELP(usage: wetbed status [SWEEP | JOB]

Without a name: every sweep, one line each (name, display name, state, job counts). With a
sweep: its jobs with state and swept values ("(resumed)" for a job resumed from a
checkpoint). With a job (sweeps/N/jobs/K): state, attempts, values, failure reason, the latest
checkpoint's time, what it needs (the solver's estimate) and each attempt with its worker, host,
Slurm job, simulated-time span, outcome and message. States are words ("succeeded"); --json
keeps the API's names ("SUCCEEDED").

Exit codes: 0 ok, 4 no such sweep or job, 5 cannot reach the server or the token was refused.
)HELP"},
      {"watch", R"HELP(usage: wetbed watch SWEEP [--interval S]

Follows a sweep until every job has finished, asking the server every S seconds (0.1 to 3600,
default 2). On a terminal: a progress bar per job and overall, redrawn in place, with the live
slip estimate and, for failed and cancelled jobs, the reason. Into a file or pipe: one line
per change of a job's state ("sweeps/1/jobs/0  succeeded"; "failed: REASON"), a first line
with the job counts and a last one when the sweep has ended. --json: one JSON object per line
per update. A server that stops answering (a restart) is waited out for about a minute.

Exit codes: 0 every job succeeded, 1 a job failed, 8 a job was cancelled and none failed,
2 usage, 4 no such sweep, 5 cannot reach the server (or no longer) or the token was refused.
)HELP"},
      {"results", R"HELP(usage: wetbed results SWEEP [--format table|csv|json] [--group]

One row per job: job, state, the swept values and the summary numbers (slip_over_vt_mean,
_std, _sem, steady, Z_mean, ... whichever the jobs have). The table pads columns by display
width (names in any script line up) and shows six significant digits; csv and json give
numbers in their shortest exact form (0.1, 3e-07). The error of the mean (slip_over_vt_sem) of
a run that found no steady state is empty (csv), null (json), blank (table): its summary holds
0 there, not a measured error. Failed and cancelled jobs give their reason (a line under the
table, a failure_reason column or key). csv and json keep the API's state names (SUCCEEDED).

Replicates (the points of a sweep with replicates > 1): the table adds a second one with the
replicates of each point combined; --group prints only that, in any format: per point the
swept values, replicates (the succeeded jobs combined), jobs (all of the point), and per
summary number its mean over the replicates (the mean of the means) and QUANTITY_se, the
standard error across them (sample standard deviation / sqrt(replicates); empty below two).

Exit codes: 0 ok, 2 usage, 4 no such sweep, 5 cannot reach the server or the token was refused.
)HELP"},
      {"download", R"HELP(usage: wetbed download SWEEP|JOB [-o DIR] [--overwrite]

Writes each succeeded job's result file as DIR/sweeps-N-jobs-K.h5 (DIR default .), checked
against its SHA-256, through a temporary file, fsync and rename. A file already there with the
same content is left ("unchanged"); one with other content is kept unless --overwrite. A
sweep's jobs without a result are skipped and counted by state.

Exit codes: 0 ok, 4 no such sweep or job, a job without a result, or a sweep none of whose
jobs has one (nothing is written), 5 cannot reach the server or the token was refused, 6 a file
did not match its checksum (nothing written for it), 7 a file could not be written or exists
with other content.
)HELP"},
      {"cancel", R"HELP(usage: wetbed cancel SWEEP|JOB

Cancels queued and running jobs (a running worker stops at its next heartbeat); finished jobs
keep their results. Prints the sweep or job with its state.

Exit codes: 0 ok, 3 the job has finished already, 4 no such sweep or job, 5 cannot reach the
server or the token was refused.
)HELP"},
      {"retry", R"HELP(usage: wetbed retry JOB
       wetbed retry SWEEP --failed

Queues a failed or cancelled job again with a fresh allowance of attempts (its history is
kept); with --failed, every failed job of the sweep, one line each ("no failed job to retry"
when there is none; a job the server refuses is named on stderr and the others still go).

Exit codes: 0 ok, 2 usage, 3 refused (the job is not failed or cancelled), 4 no such sweep or
job, 5 cannot reach the server or the token was refused.
)HELP"},
      {"plot", R"HELP(usage: wetbed plot SWEEP --x AXIS --y QUANTITY -o FILE.png [--script FILE.gp]

QUANTITY (a summary number, e.g. slip_over_vt_mean) against AXIS, with gnuplot, error bars
from QUANTITY's _std partner where the jobs have one. AXIS is a swept key or a product of
powers of swept keys: 'Bo*Lambda^0.25', 'Bo Lambda^0.25' (a space multiplies), 'Bo/phi^-0.5',
'Bo^(1.5)'. The axes leave a margin around the points and their error bars, and the key sits
below the plot. --script also writes the gnuplot script, with the points in it, to restyle.

Exit codes: 0 ok, 2 usage (a malformed AXIS, a key the sweep does not vary, a value that is no
finite number), 4 no finished job has the axis and the quantity, 5 cannot reach the server or
the token was refused, 7 gnuplot failed or the script could not be written.
)HELP"},
      {"bundle", R"HELP(usage: wetbed bundle JOB -o DIR [--overwrite] [--no-result] [--no-checkpoint]

Everything needed to reproduce or report one job, in DIR (made when missing; an existing DIR
that is not empty is refused unless --overwrite):
  README.md     the job, its state and reason, the attempts with their workers, hosts, Slurm
                jobs, outcomes, messages and logs, the solver build, what the bundle lacks and why
  scene.toml    the scene as run (every default filled in)
  job.json      the job as `wetbed --json status JOB` gives it
  sweep.toml    the sweep file it came from (when the server has its text)
  replay.sh     the one `wetbed-worker run` command that replays the job here, resumed from
                checkpoint.h5 when the bundle has one and the job has not succeeded
                ($WETBED_WORKER names another wetbed-worker binary)
  result.h5     the result file of a succeeded job, checked against its SHA-256
                (left out with --no-result)
  checkpoint.h5 the job's latest checkpoint, when the server holds one, checked against its
                SHA-256 (streamed to disk; left out with --no-checkpoint)
  attempt-N.log the end of the worker's log of attempt N (at most 64 KiB), for each attempt
                whose worker sent it: a failed or given-back one

Exit codes: 0 ok, 2 usage, 4 no such job, 5 cannot reach the server or the token was refused,
6 the result or checkpoint did not match its checksum (no bundle is written), 7 DIR could not be
written or is not empty.
)HELP"},
  };
  return h;
}

}  // namespace

std::string command_help(const std::string& command) {
  const auto it = helps().find(command);
  return it == helps().end() ? std::string() : it->second + kCommon;
}

}  // namespace wetbed::client

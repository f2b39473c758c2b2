#include "attempt_log.hpp"

namespace wetbed::worker {

AttemptLog::AttemptLog(std::ostream& stream, size_t keep)
    : stream_(stream), keep_(keep < 1024 ? 1024 : keep), tee_(stream.rdbuf(), *this) {
  stream_.rdbuf(&tee_);
}

AttemptLog::~AttemptLog() { stream_.rdbuf(tee_.target()); }

void AttemptLog::begin() {
  std::lock_guard lock(mu_);
  kept_.clear();
  total_ = 0;
}

void AttemptLog::keep(const char* s, size_t n) {
  kept_.append(s, n);
  total_ += n;
  if (kept_.size() > 2 * keep_) kept_.erase(0, kept_.size() - keep_);
}

std::string AttemptLog::tail() const {
  std::lock_guard lock(mu_);
  if (total_ <= keep_) return kept_;
  constexpr size_t kNoteRoom = 160;  // the note below is shorter
  size_t from = kept_.size() - (keep_ - kNoteRoom);
  const size_t line = kept_.find('\n', from);
  if (line != std::string::npos && line + 1 < kept_.size() && line + 1 - from <= 1000) from = line + 1;
  const uint64_t cut = total_ - (kept_.size() - from);
  return "[wetbed-worker: the first " + std::to_string(cut) + " of " + std::to_string(total_) +
         " bytes of this attempt's log were cut; the last " + std::to_string(kept_.size() - from) + " follow]\n" +
         kept_.substr(from);
}

AttemptLog::Tee::int_type AttemptLog::Tee::overflow(int_type c) {
  if (traits_type::eq_int_type(c, traits_type::eof())) return traits_type::not_eof(c);
  const char ch = traits_type::to_char_type(c);
  std::lock_guard lock(log_.mu_);
  log_.keep(&ch, 1);
  return to_->sputc(ch);
}

std::streamsize AttemptLog::Tee::xsputn(const char* s, std::streamsize n) {
  if (n <= 0) return 0;
  std::lock_guard lock(log_.mu_);
  log_.keep(s, static_cast<size_t>(n));
  return to_->sputn(s, n);
}

int AttemptLog::Tee::sync() {
  std::lock_guard lock(log_.mu_);
  return to_->pubsync();
}

}  // namespace wetbed::worker

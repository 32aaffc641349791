#include "server/daemon/metrics.hpp"

#include <sstream>

namespace fusion::daemon {

std::string prometheus_label(const std::string& value) {
  std::string out;
  for (char c : value) {
    if (c == '\\' || c == '"') {
      out += '\\';
      out += c;
    } else if (c == '\n') {
      out += "\\n";
    } else {
      out += c;
    }
  }
  return out;
}

std::string Metrics::prometheus() const {
  std::ostringstream o;
  o << "# HELP fusiond_frames_ingested_total Frames acknowledged since start.\n"
       "# TYPE fusiond_frames_ingested_total counter\n"
    << "fusiond_frames_ingested_total " << frames_.load() << "\n"
    << "# HELP fusiond_frame_bytes_ingested_total Bytes of acknowledged frames since start.\n"
       "# TYPE fusiond_frame_bytes_ingested_total counter\n"
    << "fusiond_frame_bytes_ingested_total " << frame_bytes_.load() << "\n";
  std::lock_guard lock(mutex_);
  o << "# HELP fusiond_http_requests_total HTTP requests answered, by method and status.\n"
       "# TYPE fusiond_http_requests_total counter\n";
  for (const auto& [key, n] : requests_)
    o << "fusiond_http_requests_total{method=\"" << prometheus_label(key.first) << "\",code=\""
      << key.second << "\"} " << n << "\n";
  o << "# HELP fusiond_connections_refused_total Connections answered 503 or 429 and closed "
       "before a request was read, by the cap they were over.\n"
       "# TYPE fusiond_connections_refused_total counter\n";
  for (const char* reason : {"per_address", "total"}) {
    const auto it = refused_.find(reason);
    o << "fusiond_connections_refused_total{reason=\"" << reason << "\"} "
      << (it == refused_.end() ? 0 : it->second) << "\n";
  }
  o << "# HELP fusiond_jobs_finished_total Jobs that ended since start, by final state.\n"
       "# TYPE fusiond_jobs_finished_total counter\n";
  for (const auto& [state, n] : jobs_finished_)
    o << "fusiond_jobs_finished_total{state=\"" << state << "\"} " << n << "\n";
  o << "# HELP fusiond_stage_seconds Time spent in job stages.\n"
       "# TYPE fusiond_stage_seconds summary\n";
  for (const auto& [name, s] : stages_) {
    o << "fusiond_stage_seconds_sum{stage=\"" << name << "\"} " << s.sum << "\n";
    o << "fusiond_stage_seconds_count{stage=\"" << name << "\"} " << s.count << "\n";
  }
  return o.str();
}

}  // namespace fusion::daemon

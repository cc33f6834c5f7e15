// watch: follows a job's event stream to its end, reconnecting when it drops.
#include <sys/ioctl.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <string>
#include <thread>

#include "client_error.h"
#include "commands.h"
#include "event_stream.h"
#include "retry.h"
#include "wire.h"

namespace radbake::client {
namespace {

// A terminal cannot show more, and a redraw per iteration of a fast bake would be most of the work.
constexpr auto kRedrawInterval = std::chrono::milliseconds(100);

std::string format(const char* pattern, auto... values) {
  char text[512];
  std::snprintf(text, sizeof text, pattern, values...);
  return text;
}

// What the events have said so far, for the live line.
struct Latest {
  v1::JobStatus::State state = v1::JobStatus::STATE_UNSPECIFIED;
  std::int64_t iteration = 0;
  double residual = 1;
  double elapsed_s = 0;
  double eta_s = -1;
  int queue_position = 0;
};

// Prints the events: as JSON lines on stdout, as one live line on a terminal, or as a line per
// state change on a log (stderr not a terminal).
class EventPrinter {
 public:
  EventPrinter(std::string job_id, bool json) : job_id_(std::move(job_id)), json_(json), terminal_(isatty(STDERR_FILENO)) {}

  void print(const v1::Event& event) {
    bool state_changed = false;
    if (event.has_status()) {
      const auto& status = event.status();
      state_changed = status.state() != latest_.state;
      latest_ = {status.state(), status.iteration(), status.residual(), status.elapsed_s(), status.eta_s(),
                 status.queue_position()};
    } else if (event.has_progress()) {
      const auto& progress = event.progress();
      latest_.iteration = progress.iteration();
      latest_.residual = progress.residual();
      latest_.elapsed_s = progress.elapsed_s();
      latest_.eta_s = progress.eta_s();
    }

    if (json_) {
      std::printf("%s\n", wire::to_json(event).c_str());
      std::fflush(stdout);
    } else if (terminal_) {
      const auto now = Clock::now();
      if (state_changed || now - last_draw_ >= kRedrawInterval) {
        draw_live_line();
        last_draw_ = now;
      }
    } else if (state_changed && !wire::is_finished(latest_.state)) {  // the summary says the end
      std::fprintf(stderr, "%s\n", describe_latest().c_str());
    }
  }

  // Any other line on stderr goes through here, so it does not land in the middle of the live one.
  void note(const std::string& line) {
    clear_live_line();
    std::fprintf(stderr, "%s\n", line.c_str());
  }

  void clear_live_line() {
    if (!line_shown_) return;
    std::fputs("\r\x1b[K", stderr);
    line_shown_ = false;
  }

 private:
  std::string describe_latest() const {
    std::string line = job_id_ + "  " + v1::JobStatus::State_Name(latest_.state);
    if (latest_.state == v1::JobStatus::QUEUED) {
      if (latest_.queue_position > 0) line += format("  position %d", latest_.queue_position);
      return line;
    }
    line += format("  iteration %lld  residual %.3e  elapsed %.1f s", static_cast<long long>(latest_.iteration),
                   latest_.residual, latest_.elapsed_s);
    if (!wire::is_finished(latest_.state))
      line += latest_.eta_s >= 0 ? format("  ETA %.1f s", latest_.eta_s) : std::string("  ETA ?");
    return line;
  }

  void draw_live_line() {
    std::string line = describe_latest();
    // A line that wraps cannot be rewritten with \r.
    winsize window{};
    if (ioctl(STDERR_FILENO, TIOCGWINSZ, &window) == 0 && window.ws_col > 1 && line.size() >= window.ws_col)
      line.resize(window.ws_col - 1u);
    std::fprintf(stderr, "\r\x1b[K%s", line.c_str());
    std::fflush(stderr);
    line_shown_ = true;
  }

  std::string job_id_;
  bool json_;
  bool terminal_;
  Latest latest_;
  Clock::time_point last_draw_{};
  bool line_shown_ = false;
};

// "j-... converged after 812 iterations (residual 9.8e-04) in 21.3 s".
std::string summary_line(const v1::JobStatus& status) {
  const std::string how_far = format("after %lld iterations (residual %.1e) in %.1f s",
                                     static_cast<long long>(status.iteration()), status.residual(), status.elapsed_s());
  switch (status.state()) {
    case v1::JobStatus::CONVERGED: return status.id() + " converged " + how_far;
    case v1::JobStatus::STOPPED:
      return status.id() + " stopped" + (status.stop_reason().empty() ? "" : " on " + status.stop_reason()) + " " +
             how_far;
    case v1::JobStatus::CANCELLED:
      return status.id() + " cancelled " + how_far + (status.partial() ? "; partial results kept" : "; no results");
    case v1::JobStatus::FAILED:
      return status.id() + " failed " + how_far + ": error: " + status.error().code() + ": " + status.error().message();
    default: return status.id() + " is " + v1::JobStatus::State_Name(status.state());
  }
}

// watch_job's loop: stream, then ask for the status, then reconnect unless it is finished.
v1::JobStatus follow_events(const HttpClient& http, const std::string& job_id, EventPrinter& printer) {
  Backoff reconnect(retry_budget());
  while (true) {
    const StreamEnd end = stream_events(http.server(), job_id, [&](const v1::Event& event) {
      printer.print(event);
      // The final status is the last event; no need to wait for the server's close.
      return !(event.has_status() && wire::is_finished(event.status().state()));
    });
    if (end.saw_event) reconnect.reset();

    // Ask rather than trust the stream: it may have dropped between the last event and the end.
    const v1::JobStatus status = get_status(http, job_id);
    if (wire::is_finished(status.state())) {
      printer.clear_live_line();
      std::fprintf(stderr, "%s\n", summary_line(status).c_str());
      return status;
    }

    const auto delay = reconnect.next_delay(end.retry_after);
    const std::string stream_url = http.server().ws_url(job_path(job_id) + "/events");
    if (!delay)
      throw ClientError(kExitUnreachable, "radbake: giving up on the event stream " + stream_url + " " +
                                              attempts_text(reconnect) + ": " + end.why);
    printer.note("radbake: event stream " + stream_url + ": " + end.why + "; job " + job_id + " is " +
                 v1::JobStatus::State_Name(status.state()) + ", reconnecting in " + seconds_text(*delay));
    std::this_thread::sleep_for(*delay);
  }
}

}  // namespace

v1::JobStatus watch_job(const HttpClient& http, const std::string& job_id, bool json) {
  EventPrinter printer(job_id, json);
  try {
    return follow_events(http, job_id, printer);
  } catch (const ClientError&) {
    printer.clear_live_line();  // main() prints the error on a clean line
    throw;
  }
}

}  // namespace radbake::client

// radbake-server: `serve` runs the daemon (docs/api.md); `bake` runs one bake in-process and
// writes its outputs.
#include <dlfcn.h>
#include <malloc.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <thread>

#include <CLI/CLI.hpp>
#include <boost/asio/io_context.hpp>
#include <boost/asio/signal_set.hpp>

#include "bake_session.h"
#include "http_server.h"
#include "job_service.h"

namespace {

// "HOST:PORT" (or "[v6]:PORT") -> endpoint; throws naming the text.
boost::asio::ip::tcp::endpoint parse_listen(const std::string& text) {
  const std::size_t colon = text.rfind(':');
  if (colon == std::string::npos) throw std::invalid_argument("--listen '" + text + "': expected HOST:PORT");
  std::string host = text.substr(0, colon);
  if (host.size() >= 2 && host.front() == '[' && host.back() == ']') host = host.substr(1, host.size() - 2);
  boost::system::error_code ec;
  const auto address = boost::asio::ip::make_address(host, ec);
  if (ec) throw std::invalid_argument("--listen '" + text + "': '" + host + "' is not an IP address");
  int port = -1;
  try {
    port = std::stoi(text.substr(colon + 1));
  } catch (const std::exception&) {
  }
  if (port < 0 || port > 65535) throw std::invalid_argument("--listen '" + text + "': bad port");
  return {address, static_cast<unsigned short>(port)};
}

int serve(const std::string& listen, const radbake::service::ServiceOptions& options, const radbake::service::HttpOptions& http,
          int threads, bool insecure) {
  using namespace radbake::service;
  const auto endpoint = parse_listen(listen);
  // Beyond loopback, anyone who reaches the port could submit and cancel: a token is required,
  // unless the operator says the network itself is trusted.
  if (!endpoint.address().is_loopback() && !http.auth) {
    if (!insecure)
      throw std::runtime_error("--listen " + listen +
                               " is reachable beyond this machine: give --auth-token-file (docs/farm.md), or --insecure for a trusted network");
    std::cerr << "warning: --insecure: anyone who reaches " << listen << " may submit, cancel and fetch jobs" << std::endl;
  }
  if (!endpoint.address().is_loopback() && http.auth && !http.tls)
    std::cerr << "warning: without --tls-cert, API tokens cross the network in clear text" << std::endl;
  // glibc raises its mmap threshold (from 128 KiB up to 32 MiB) each time an mmapped block is
  // freed, after which a daemon's large transient buffers (uploads, snapshots, encoded frames)
  // come from the arenas, where what stays allocated beside them keeps their pages resident:
  // radbake_load ended 23.8 MiB above its start. A fixed threshold keeps them in mmap, returned
  // when freed: +12.9 MiB (docs/reliability.md "Load").
  ::mallopt(M_MMAP_THRESHOLD, 128 * 1024);
  Metrics metrics;
  JobService jobs(options, metrics);
  std::vector<std::string> log;
  jobs.start(log);
  for (const std::string& line : log) std::cerr << line << "\n";
#if defined(__SANITIZE_ADDRESS__)
  // LeakSanitizer can name lavapipe's own leftovers (tests/lsan.supp suppresses them) only while
  // the driver is mapped, and destroying the last Vulkan instance at exit unmaps it: pin it.
  dlopen("libvulkan_lvp.so", RTLD_NOW | RTLD_NOLOAD | RTLD_NODELETE);
#endif

  boost::asio::io_context io(threads);
  HttpServer server(io, jobs, metrics, http);
  const auto bound = server.listen(endpoint);
  const std::string url =
      std::string(http.tls ? "https://" : "http://") + (bound.address().is_v6() ? "[" + bound.address().to_string() + "]" : bound.address().to_string()) + ":" + std::to_string(bound.port());
  std::cout << "listening on " << url << std::endl;
  if (http.web_dir.empty()) std::cout << "web page: none: " << http.web_missing_reason << std::endl;
  else std::cout << "web page: " << url << "/ (from " << http.web_dir.string() << ")" << std::endl;

  // SIGTERM/SIGINT drain (docs/api.md): readyz turns 503 at once, running bakes re-queue at
  // their next iteration; the network keeps serving status until the workers are done.
  boost::asio::signal_set signals(io, SIGTERM, SIGINT);
  std::thread drainer;
  signals.async_wait([&](const boost::system::error_code& ec, int signal) {
    if (ec) return;
    std::cerr << "signal " << signal << ": draining" << std::endl;
    drainer = std::thread([&] {
      jobs.drain();
      server.stop_accepting();
      std::cerr << "drained; exiting" << std::endl;
      io.stop();
    });
  });
  std::vector<std::thread> pool;
  for (int i = 1; i < threads; ++i) pool.emplace_back([&] { io.run(); });
  io.run();
  for (std::thread& t : pool) t.join();
  if (drainer.joinable()) drainer.join();
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"radbake-server: lightmap baking by progressive radiosity"};
  app.require_subcommand(1);

  std::string scene_path, out_dir;
  std::vector<std::string> settings_kv;
  bool quiet = false;
  CLI::App* bake_cmd = app.add_subcommand("bake", "Bake one scene in-process (no network) and write its lightmaps");
  bake_cmd->add_option("scene", scene_path, "glTF 2.0 or GLB scene")->required();
  bake_cmd->add_option("--out", out_dir, "Output directory")->required();
  bake_cmd->add_option("--set", settings_kv, "Setting key=value (docs/settings.md); repeatable");
  bake_cmd->add_flag("--quiet", quiet, "No progress on stderr");
  CLI::App* estimate_cmd =
      app.add_subcommand("estimate", "Print what a bake of the scene would cost at most (the daemon's budgets, docs/api.md), as JSON");
  estimate_cmd->add_option("scene", scene_path, "glTF 2.0 or GLB scene")->required();
  estimate_cmd->add_option("--set", settings_kv, "Setting key=value (docs/settings.md); repeatable");

  std::string listen = "127.0.0.1:8765";
  radbake::service::ServiceOptions service_options;
  radbake::service::HttpOptions http_options;
  int threads = 2;
  double max_body_mb = 256;
  CLI::App* serve_cmd = app.add_subcommand("serve", "Run the baking daemon: HTTP + WebSocket job API (docs/api.md)");
  serve_cmd->add_option("--listen", listen, "HOST:PORT to bind; port 0 picks a free one")->capture_default_str();
  serve_cmd->add_option("--data-dir", service_options.data_dir, "Job directories (kept across restarts)")->capture_default_str();
  serve_cmd->add_option("--gpu-contexts", service_options.gpu_contexts, "Bakes that run at once, one GPU context each")
      ->check(CLI::Range(1, 64))->capture_default_str();
  serve_cmd->add_option("--threads", threads, "Network threads")->check(CLI::Range(1, 256))->capture_default_str();
  serve_cmd->add_option("--setup-threads", http_options.setup_threads, "Threads that read submissions (parse the upload and its scene), off the network threads")
      ->check(CLI::Range(1, 64))
      ->capture_default_str();
  serve_cmd->add_option("--max-pending-submissions", http_options.max_pending_submissions,
                        "Submissions being read at once, beyond which one is answered 503 busy")
      ->check(CLI::Range(1, 100000))
      ->capture_default_str();
  serve_cmd->add_option("--max-body-mb", max_body_mb, "Largest accepted upload, MiB")->check(CLI::Range(0.001, 65536.0))->capture_default_str();
  serve_cmd->add_option("--max-queue", service_options.max_queue, "Queued jobs before submissions get 429")->capture_default_str();
  serve_cmd
      ->add_option("--max-attempts", service_options.max_attempts,
                   "A job the daemon dies during this many times ends FAILED (crashed) instead of running again")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  serve_cmd->add_option("--max-texels", service_options.max_texels,
                        "Budget: a job's lightmap.resolution^2 at most (refused at submission with 422 over_budget; 0: none)")
      ->capture_default_str();
  serve_cmd->add_option("--max-triangles", service_options.max_triangles, "Budget: a scene's triangles at most (0: none)")
      ->capture_default_str();
  serve_cmd->add_option("--max-job-memory-mb", service_options.max_job_memory_mb,
                        "Budget: a bake's estimated peak memory, MiB (default: 3/4 of this machine's memory over --gpu-contexts; 0: none)");
  serve_cmd->add_option("--max-output-mb", service_options.max_output_mb, "Budget: a job's estimated result files, MiB (0: none)")
      ->capture_default_str();
  serve_cmd
      ->add_option("--max-job-seconds", service_options.max_job_seconds,
                   "Budget: a job's solver time, seconds: a larger solver.max_seconds is refused (422 over_budget), a job "
                   "without one stops there with its results (STOPPED, max_seconds); 0: none")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  serve_cmd
      ->add_option("--max-environment-pixels", service_options.max_environment_pixels,
                   "Budget: an uploaded environment map's width x height at most (0: none)")
      ->capture_default_str();
  serve_cmd->add_option("--max-connections", http_options.max_connections,
                        "Open HTTP and WebSocket connections beyond which a new one is answered 503 and closed (keep it under ulimit -n)")
      ->check(CLI::Range(1, 1000000))
      ->capture_default_str();
  serve_cmd->add_option("--allow-origin", http_options.cross_site.allowed_origins,
                        "A web origin (scheme://host[:port], or *) whose pages may submit, cancel and subscribe; "
                        "the daemon's own page always may (repeatable)");
  serve_cmd->add_option("--allow-host", http_options.cross_site.allowed_hosts,
                        "Bound to loopback: another Host name to answer to besides localhost, 127.0.0.1 and [::1] (repeatable)");
  serve_cmd->add_option("--device", service_options.device, "GPU for every context: name substring or index (default: the best)");
  std::size_t ws_max_pending_kb = http_options.websocket_max_pending_bytes / 1024;
  serve_cmd->add_option("--ws-max-pending-kb", ws_max_pending_kb, "Unsent events a subscriber may fall behind before it is closed, KiB")
      ->check(CLI::Range(std::size_t{1}, std::size_t{1} << 30))->capture_default_str();
  serve_cmd->add_flag("--vulkan-validation", service_options.validation, "Khronos validation layer on (messages to stderr)");
  serve_cmd->add_option("--queue", service_options.queue_url,
                        "nats://HOST:PORT: one daemon of a farm on NATS JetStream (docs/farm.md); default: this daemon's own queue")
      ->envname("RADBAKE_QUEUE");
  serve_cmd->add_option("--daemon-name", service_options.daemon_name, "This daemon in a farm's records (default: HOSTNAME-PID)");
  int ack_wait_s = static_cast<int>(service_options.farm_ack_wait.count());
  serve_cmd->add_option("--farm-ack-wait", ack_wait_s,
                        "Seconds without a heartbeat after which a farm gives a daemon's job to another")
      ->check(CLI::Range(2, 3600))
      ->capture_default_str();
  std::string auth_token_file;
  bool insecure = false;
  serve_cmd->add_option("--auth-token-file", auth_token_file,
                        "API tokens, one per line (or sha256:<hex> of one): every /v1 request then needs Authorization: Bearer TOKEN")
      ->check(CLI::ExistingFile);
  serve_cmd->add_flag("--public-metrics", http_options.public_metrics, "With --auth-token-file: /metrics answers without a token");
  std::string tls_cert, tls_key;
  serve_cmd->add_option("--tls-cert", tls_cert, "PEM certificate chain: serve https:// and wss:// only (with --tls-key)")->check(CLI::ExistingFile);
  serve_cmd->add_option("--tls-key", tls_key, "PEM private key of --tls-cert")->check(CLI::ExistingFile);
  serve_cmd->add_flag("--insecure", insecure, "Listen beyond loopback without --auth-token-file (a trusted network only)");
  // The page built with the daemon (web/, docs/web.md); a build without Node.js has none.
  std::string web_dir = RADBAKE_WEB_DIR;
  serve_cmd->add_option("--web-dir", web_dir, "The built web page served at / (empty: none)")->capture_default_str();

  CLI11_PARSE(app, argc, argv);

  if (estimate_cmd->parsed()) {
    try {
      const radbake::Settings settings = radbake::parse_settings(settings_kv);
      const radbake::Scene scene = radbake::load_scene_file(scene_path);
      const radbake::BakeCost cost = radbake::Baker::estimate(scene, settings, std::filesystem::file_size(scene_path));
      std::printf("{\"texels\": %lld, \"triangles\": %lld, \"memory_bytes\": %lld, \"output_bytes\": %lld}\n",
                  static_cast<long long>(cost.texels), static_cast<long long>(cost.triangles), static_cast<long long>(cost.memory_bytes),
                  static_cast<long long>(cost.output_bytes));
      return 0;
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      return 1;
    }
  }

  if (serve_cmd->parsed()) {
    try {
      http_options.max_body_bytes = static_cast<std::size_t>(max_body_mb * 1024 * 1024);
      if (serve_cmd->count("--max-job-memory-mb") == 0) {
        // Every context may bake at once: each gets its share of three quarters of the memory.
        const long long pages = ::sysconf(_SC_PHYS_PAGES), page = ::sysconf(_SC_PAGESIZE);
        if (pages > 0 && page > 0)
          service_options.max_job_memory_mb = pages * page / (1 << 20) * 3 / 4 / std::max(service_options.gpu_contexts, 1);
      }
      http_options.websocket_max_pending_bytes = ws_max_pending_kb * 1024;
      if (web_dir.empty()) {
        http_options.web_missing_reason = std::string(RADBAKE_WEB_DIR).empty()
                                              ? "radbake was built without its page (web/ needs Node.js and npm at build time, and RADBAKE_WEB on)"
                                              : "--web-dir is empty";
      } else if (!std::filesystem::is_regular_file(std::filesystem::path(web_dir) / "index.html")) {
        http_options.web_missing_reason = "no index.html in --web-dir " + web_dir;
        if (web_dir == RADBAKE_WEB_DIR) http_options.web_missing_reason += " (build the target radbake_web)";
      } else {
        http_options.web_dir = web_dir;
      }
      if (!auth_token_file.empty()) {
        http_options.auth = radbake::service::Authenticator::from_file(auth_token_file);
        std::cout << "auth: " << http_options.auth->token_count() << " token(s) from " << auth_token_file << std::endl;
      }
      service_options.farm_ack_wait = std::chrono::seconds(ack_wait_s);
      if (tls_cert.empty() != tls_key.empty()) throw std::runtime_error("--tls-cert and --tls-key go together");
      if (!tls_cert.empty()) http_options.tls = radbake::service::make_tls_context(tls_cert, tls_key);
      // Submissions are read into files here. What a daemon that died while reading left is
      // nobody's. Where the directory cannot be made (a full disk), uploads stay in memory.
      {
        const std::filesystem::path uploads = service_options.data_dir / "uploads";
        std::error_code ec;
        std::filesystem::create_directories(uploads, ec);
        for (auto it = std::filesystem::directory_iterator(uploads, ec); !ec && it != std::filesystem::directory_iterator(); it.increment(ec))
          std::filesystem::remove(it->path(), ec);
        if (std::filesystem::is_directory(uploads)) http_options.upload_dir = uploads;
        else std::cerr << "warning: " << uploads.string() << " cannot be made; uploads are held in memory" << std::endl;
      }
      return serve(listen, service_options, http_options, threads, insecure);
    } catch (const std::exception& e) {
      std::cerr << "error: " << e.what() << "\n";
      return 1;
    }
  }

  try {
    const radbake::Settings settings = radbake::parse_settings(settings_kv);
    radbake::Scene scene = radbake::load_scene_file(scene_path);
    for (const std::string& w : scene.report.warnings) std::cerr << "warning: " << w << "\n";
    // One slot on gpu.device (a reference bake does not use it, and bakes without one). Never
    // destroyed: the process ends right after, and tearing the instance down first unloads the
    // driver, whose last allocations LeakSanitizer would then report from an unknown module.
    // Held by a static, so that LeakSanitizer sees it reachable (as the tests' shared context).
    static radbake::Baker* const kept = new radbake::Baker({.device = settings.gpu_device, .slots = 1});
    radbake::Baker& baker = *kept;
    if (const auto refusal = baker.refuse(settings)) throw std::runtime_error(refusal->message);
    const auto session = baker.begin(0, std::move(scene), settings);
    const bool tty = isatty(fileno(stderr));
    session->run([&](const radbake::SolverProgress& p) {
      if (!quiet && tty && (p.iteration % 16 == 0))
        std::fprintf(stderr, "\riteration %lld  residual %.3e  %.1f s   ", static_cast<long long>(p.iteration), p.residual,
                     p.elapsed_ms / 1000);
      return true;
    });
    session->write_results(out_dir);
    if (!quiet) {
      const radbake::BakeResult& result = session->result();
      if (tty) std::fprintf(stderr, "\n");
      std::fprintf(stderr, "%s after %lld iterations (residual %.3e), %zu texels, %.1f s; wrote %s\n",
                   radbake::to_string(result.solution.stop_reason), static_cast<long long>(result.solution.last.iteration),
                   result.solution.last.residual, result.elements.size(),
                   (result.timings.atlas_ms + result.timings.elements_ms + result.timings.solve_ms) / 1000, out_dir.c_str());
    }
    return 0;
  } catch (const radbake::SettingsError& e) {
    std::cerr << "error: setting " << e.what() << "\n";
  } catch (const radbake::SceneError& e) {
    std::cerr << "error: scene " << e.what() << "\n";
  } catch (const std::exception& e) {
    std::cerr << "error: " << e.what() << "\n";
  }
  return 1;
}

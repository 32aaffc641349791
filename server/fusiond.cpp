// fusiond: the reconstruction service. Serves the HTTP/JSON API of proto/openapi.yaml on
// --listen, keeps scans, frames and outputs in the embedded store under --data, and runs jobs on
// worker threads sharing one Vulkan context.

#include <pthread.h>
#include <signal.h>

#include <charconv>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "gpu/vk/context.hpp"
#include "server/daemon/jobs.hpp"
#include "server/daemon/metrics.hpp"
#include "server/http/api.hpp"
#include "server/http/server.hpp"
#include "server/store/store.hpp"

namespace {

using namespace fusion;

const char* kUsage =
    "usage: fusiond [options]\n"
    "The fusiond reconstruction service: an HTTP/JSON API (proto/openapi.yaml) for uploading\n"
    "RGB-D scans frame by frame and downloading their meshes, with an embedded store (SQLite\n"
    "in WAL mode plus files) that survives restarts and crashes.\n"
    "  --listen HOST:PORT     address to serve on (default 127.0.0.1:8080; port 0 = any)\n"
    "  --data DIR             the store: database, frames, outputs (default ./fusiond-data;\n"
    "                         created if missing)\n"
    "  --store URL            the records: 'sqlite' (default: DATA/fusiond.db) or a PostgreSQL\n"
    "                         URL, postgresql://USER[:PASSWORD]@HOST[:PORT]/DB[?...], shared\n"
    "                         by every node; fusiond creates and migrates the schema\n"
    "  --blobs DIR|s3://BUCKET/PREFIX  frames and outputs (default DATA); a directory every\n"
    "                         node mounts (NFS, a ReadWriteMany volume) when the records are\n"
    "                         shared, or a bucket on S3, MinIO or Ceph RGW (path-style)\n"
    "  --s3-endpoint URL      the S3 server, http(s)://HOST[:PORT] (default AWS_ENDPOINT_URL,\n"
    "                         else https://s3.REGION.amazonaws.com)\n"
    "  --s3-region R          default AWS_REGION, else us-east-1\n"
    "  --s3-access-key K, --s3-secret-key S  default AWS_ACCESS_KEY_ID, AWS_SECRET_ACCESS_KEY\n"
    "                         (and AWS_SESSION_TOKEN); without keys, temporary ones from STS\n"
    "                         (AWS_WEB_IDENTITY_TOKEN_FILE + AWS_ROLE_ARN, AWS_ENDPOINT_URL_STS)\n"
    "                         or a container endpoint (AWS_CONTAINER_CREDENTIALS_FULL_URI),\n"
    "                         fetched again before they expire\n"
    "  --s3-retry-s S         how long a failing S3 request is retried before the API answers\n"
    "                         503 (default 4)\n"
    "  --role all|api|worker  all (default): serve the API and run jobs; api: serve the API and\n"
    "                         run no jobs (it opens no Vulkan device); worker: run jobs, serve\n"
    "                         only /healthz, /readyz and /metrics\n"
    "  --lease-s S            a running job's lease, renewed every S/3 s; a job whose worker\n"
    "                         died is taken over by another once S s passed (default 30)\n"
    "  --workers N            jobs run at once, sharing the GPU (default 1)\n"
    "  --live-fusion on|off   fuse open scans while their frames arrive, with a live preview\n"
    "                         (default on with --role all; off: a scan is fused after finish;\n"
    "                         api and worker nodes do not fuse live, which would only duplicate\n"
    "                         the work across nodes)\n"
    "  --fusion-workers N     GPU threads fusing open scans, taking turns (default 1)\n"
    "  --live-scans N         open scans fused at once; more wait for a slot (default 4)\n"
    "  --live-gpu-memory-mb N  GPU memory for all open scans' volumes together; each takes its\n"
    "                         max_gpu_memory_mb or N / --live-scans (default: half the device's)\n"
    "  --max-connections N    connections open at once, each served on its own thread; more\n"
    "                         get 503 (default 512)\n"
    "  --http-threads N       the same as --max-connections (older name)\n"
    "  --max-connections-per-address N  connections open at once from one client address\n"
    "                         (an IPv6 client's /64; loopback too); more get 429 with\n"
    "                         Retry-After and are closed, so one client cannot hold every\n"
    "                         connection (default 64; 0: no cap, e.g. behind a proxy that\n"
    "                         all clients come through)\n"
    "  --max-body-mb N        largest request body in MiB; larger ones get 413, chunked ones\n"
    "                         too, before the token is checked (default 256)\n"
    "  --max-body-memory-mb N  request bodies held in memory at once, over all requests, in\n"
    "                         MiB; a body that does not fit gets 503 before it is read\n"
    "                         (default 1024, at least --max-body-mb)\n"
    "  --header-timeout S     the request line and headers must arrive within S seconds, else\n"
    "                         408 (default 10); they are capped at 64 KiB and 100 lines (431)\n"
    "  --request-timeout S    a whole request (but a frame stream) must arrive within S seconds\n"
    "                         (default 600)\n"
    "  --min-rate-kib N       a body must arrive at N KiB/s at least, over each 10 s (default\n"
    "                         4; 0: no minimum); frame streams at 1 KiB/s over\n"
    "                         --stream-idle-timeout\n"
    "  --read-timeout S       drop a client that stalls S seconds mid-request (default 30)\n"
    "  --write-timeout S      drop a client that does not read for S seconds (default 30)\n"
    "  --max-attempts N       a job that the daemon died during N times is failed (default 3)\n"
    "  --quarantine-unknown yes  start even when more files than a crash leaves have no row in\n"
    "                         the database (a lost or damaged -wal): they are moved to\n"
    "                         DATA/quarantine/<time>, never deleted (default no: refuse to start)\n"
    "  --reimport-quarantine  do not serve: put quarantined scans back and exit (run it\n"
    "                         with fusiond stopped, on the same --data/--store/--blobs). A\n"
    "                         scan whose row is gone is made again from its scan.json (same\n"
    "                         id, state receiving: finish it to reconstruct); frames with\n"
    "                         their metadata go back in upload order; what cannot go back is\n"
    "                         listed with the reason and stays in the quarantine\n"
    "  --device NAME|INDEX    Vulkan device (as FUSION_VK_DEVICE)\n"
    "  --port-file FILE       write the bound port there once listening (for --listen ...:0)\n"
    "  --token-file FILE      require 'Authorization: Bearer TOKEN' on /v1 and /metrics: lines\n"
    "                         'write TOKEN' (create, upload, finish, cancel, delete) or 'read\n"
    "                         TOKEN' (GET, polling); /healthz and /readyz stay open. Without it\n"
    "                         anyone who can connect may do anything: keep --listen on loopback\n"
    "  --cors-origin ORIGIN   answer browsers from ORIGIN (or '*') with CORS headers and\n"
    "                         preflights; repeatable\n"
    "  --max-streams N        frame streams (POST /v1/scans/{id}/stream) read at once; more get\n"
    "                         503 (default 4, below --max-connections)\n"
    "  --max-frame-mb N       largest frame of a stream, depth + colour, in MiB (default 32)\n"
    "  --stream-idle-timeout S  a frame stream idle for S seconds, or slower than 1 KiB/s over\n"
    "                         S seconds, is cut (408), freeing its slot (default 30)\n"
    "  --stream-batch-frames N  frames of a stream committed together (default 32), or ...\n"
    "  --stream-batch-ms MS   ... the frames that waited MS (default 200)\n"
    "  --web DIR              the dashboard's files, served at / (default: server/web of the\n"
    "                         source tree this was built from; 'none': no dashboard)\n"
    "  --kinect-replay FILE   a .kcap capture stands in for an attached Kinect: GET /v1/devices\n"
    "                         lists it and POST /v1/devices/kinect/scans replays it (demos,\n"
    "                         tests); without it live scans use the Kinect on USB\n"
    "  --config FILE          read options from FILE first: one 'name = value' per line with\n"
    "                         the names above without '--' (# starts a comment); flags given\n"
    "                         on the command line win\n"
    "  -h, --help             this text\n"
    "SIGINT/SIGTERM stop it cleanly: running jobs go back to the queue for the next start.\n";

struct Config {
  std::string listen = "127.0.0.1:8080";
  std::string data = "fusiond-data";
  std::string store;
  std::string blobs;
  store::s3::Config s3;  // --s3-*; what is left empty comes from AWS_*
  std::string role = "all";
  double lease_s = 30;
  int workers = 1;
  daemon::LiveFusionOptions live;
  int max_connections = 512;
  int max_connections_per_address = 64;
  int max_body_memory_mb = 1024;
  int header_timeout = 10;
  int request_timeout = 600;
  int min_rate_kib = 4;
  int stream_idle_timeout = 30;
  int max_body_mb = 256;
  int read_timeout = 30;
  int write_timeout = 30;
  int max_attempts = 3;
  bool quarantine_unknown = false;
  std::string device;
  std::string port_file;
  std::string token_file;
  std::vector<std::string> cors_origins;
  int max_streams = 4;
  int max_frame_mb = 32;
  int stream_batch_frames = 32;
  int stream_batch_ms = 200;
  std::string web = FUSIOND_WEB_DIR;
  std::string kinect_replay;
};

int to_int(const std::string& flag, const std::string& text, int lo, int hi) {
  int v = 0;
  auto [p, ec] = std::from_chars(text.data(), text.data() + text.size(), v);
  if (ec != std::errc() || p != text.data() + text.size() || v < lo || v > hi)
    throw std::invalid_argument("--" + flag + ": '" + text + "' is not an integer in " +
                                std::to_string(lo) + ".." + std::to_string(hi));
  return v;
}

void apply(Config& c, const std::string& name, const std::string& value) {
  if (name == "listen")
    c.listen = value;
  else if (name == "data")
    c.data = value;
  else if (name == "store")
    c.store = value;
  else if (name == "blobs")
    c.blobs = value;
  else if (name == "s3-endpoint")
    c.s3.endpoint = value;
  else if (name == "s3-region")
    c.s3.region = value;
  else if (name == "s3-access-key")
    c.s3.credentials.access_key = value;
  else if (name == "s3-secret-key")
    c.s3.credentials.secret_key = value;
  else if (name == "s3-retry-s")
    c.s3.retry_s = to_int(name, value, 0, 3600);
  else if (name == "role") {
    if (value != "all" && value != "api" && value != "worker")
      throw std::invalid_argument("--role: '" + value + "' is not all, api or worker");
    c.role = value;
  } else if (name == "lease-s")
    c.lease_s = to_int(name, value, 1, 86400);
  else if (name == "workers")
    c.workers = to_int(name, value, 1, 64);
  else if (name == "live-fusion") {
    if (value != "on" && value != "off")
      throw std::invalid_argument("--live-fusion: '" + value + "' is not on or off");
    c.live.enabled = value == "on";
  } else if (name == "fusion-workers")
    c.live.workers = to_int(name, value, 1, 16);
  else if (name == "live-scans")
    c.live.max_sessions = to_int(name, value, 1, 256);
  else if (name == "live-gpu-memory-mb")
    c.live.gpu_memory_mb = static_cast<std::uint64_t>(to_int(name, value, 1, 1 << 24));
  else if (name == "max-connections" || name == "http-threads")
    c.max_connections = to_int(name, value, 2, 16384);
  else if (name == "max-connections-per-address")
    c.max_connections_per_address = to_int(name, value, 0, 16384);
  else if (name == "max-body-memory-mb")
    c.max_body_memory_mb = to_int(name, value, 1, 1 << 20);
  else if (name == "header-timeout")
    c.header_timeout = to_int(name, value, 1, 3600);
  else if (name == "request-timeout")
    c.request_timeout = to_int(name, value, 1, 86400);
  else if (name == "min-rate-kib")
    c.min_rate_kib = to_int(name, value, 0, 1 << 20);
  else if (name == "stream-idle-timeout")
    c.stream_idle_timeout = to_int(name, value, 1, 3600);
  else if (name == "max-body-mb")
    c.max_body_mb = to_int(name, value, 1, 4096);
  else if (name == "read-timeout")
    c.read_timeout = to_int(name, value, 1, 3600);
  else if (name == "write-timeout")
    c.write_timeout = to_int(name, value, 1, 3600);
  else if (name == "max-attempts")
    c.max_attempts = to_int(name, value, 1, 100);
  else if (name == "quarantine-unknown") {
    if (value != "yes" && value != "no")
      throw std::invalid_argument("--quarantine-unknown: '" + value + "' is not yes or no");
    c.quarantine_unknown = value == "yes";
  } else if (name == "device")
    c.device = value;
  else if (name == "port-file")
    c.port_file = value;
  else if (name == "token-file")
    c.token_file = value;
  else if (name == "cors-origin")
    c.cors_origins.push_back(value);
  else if (name == "max-streams")
    c.max_streams = to_int(name, value, 1, 1024);
  else if (name == "max-frame-mb")
    c.max_frame_mb = to_int(name, value, 1, 1024);
  else if (name == "stream-batch-frames")
    c.stream_batch_frames = to_int(name, value, 1, 10000);
  else if (name == "stream-batch-ms")
    c.stream_batch_ms = to_int(name, value, 0, 60000);
  else if (name == "web")
    c.web = value;
  else if (name == "kinect-replay")
    c.kinect_replay = value;
  else
    throw std::invalid_argument("unknown option '--" + name + "'\n" + kUsage);
}

std::string trim(const std::string& s) {
  auto b = s.find_first_not_of(" \t\r");
  auto e = s.find_last_not_of(" \t\r");
  return b == std::string::npos ? "" : s.substr(b, e - b + 1);
}

void read_config(Config& c, const std::string& path) {
  std::ifstream in(path);
  if (!in) throw std::invalid_argument(path + ": cannot read the config file");
  std::string line;
  for (int n = 1; std::getline(in, line); ++n) {
    line = trim(line.substr(0, line.find('#')));
    if (line.empty()) continue;
    auto eq = line.find('=');
    if (eq == std::string::npos)
      throw std::invalid_argument(path + ":" + std::to_string(n) + ": expected 'name = value'");
    const std::string name = trim(line.substr(0, eq));
    if (name == "config") throw std::invalid_argument(path + ": a config cannot include another");
    apply(c, name, trim(line.substr(eq + 1)));
  }
}

// fusiond --reimport-quarantine: one line per quarantined record; exit 0 once nothing is left,
// 3 when something stays in the quarantine.
int reimport_quarantine(store::Store& store) {
  int frames = 0, left = 0;
  for (const store::Reimported& r : store.reimport_quarantine()) {
    std::cout << r.quarantine << " " << store::kind_name(r.kind) << " " << r.id << ": "
              << (r.recreated ? "scan re-created (receiving), " : "") << r.frames
              << " frames back, " << r.left << " files left" << (r.note.empty() ? "" : ": ")
              << r.note << "\n";
    frames += r.frames;
    left += r.left;
  }
  std::cout << "fusiond: " << frames << " frames re-imported, " << left
            << " files left in the quarantine\n";
  return left == 0 ? 0 : 3;
}

int run(int argc, char** argv) {
  Config c;
  std::vector<std::pair<std::string, std::string>> flags;
  bool reimport = false;
  for (int i = 1; i < argc; ++i) {
    std::string a = argv[i];
    if (a == "-h" || a == "--help") {
      std::cout << kUsage;
      return 0;
    }
    if (a == "--reimport-quarantine") {
      reimport = true;
      continue;
    }
    if (a.rfind("--", 0) != 0) throw std::invalid_argument("unexpected argument '" + a + "'");
    std::string name = a.substr(2), value;
    if (auto eq = name.find('='); eq != std::string::npos) {
      value = name.substr(eq + 1);
      name = name.substr(0, eq);
    } else {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
      value = argv[++i];
    }
    if (name == "config")
      read_config(c, value);
    else
      flags.emplace_back(name, value);
  }
  for (const auto& [name, value] : flags) apply(c, name, value);

  http::ServerOptions so;
  const auto colon = c.listen.rfind(':');
  if (colon == std::string::npos || colon == 0)
    throw std::invalid_argument("--listen: '" + c.listen + "' is not HOST:PORT");
  so.host = c.listen.substr(0, colon);
  so.port = to_int("listen", c.listen.substr(colon + 1), 0, 65535);
  so.max_body_bytes = static_cast<std::size_t>(c.max_body_mb) << 20;
  if (c.max_body_memory_mb < c.max_body_mb)
    throw std::invalid_argument("--max-body-memory-mb " + std::to_string(c.max_body_memory_mb) +
                                " would refuse every body of --max-body-mb " +
                                std::to_string(c.max_body_mb) + ": keep it at least as large");
  so.max_body_memory_bytes = static_cast<std::size_t>(c.max_body_memory_mb) << 20;
  so.connection.max_connections = c.max_connections;
  so.connection.max_connections_per_address = c.max_connections_per_address;
  so.connection.header_timeout_s = c.header_timeout;
  so.connection.request_timeout_s = c.request_timeout;
  so.connection.read_timeout_s = c.read_timeout;
  so.connection.write_timeout_s = c.write_timeout;
  so.connection.min_body_bytes_per_s = c.min_rate_kib * 1024.0;
  so.stream.idle_s = c.stream_idle_timeout;
  if (c.max_streams >= c.max_connections)
    throw std::invalid_argument(
        "--max-streams " + std::to_string(c.max_streams) +
        " leaves no connection for polling: keep it below --max-connections " +
        std::to_string(c.max_connections));
  so.max_streams = c.max_streams;
  so.stream.max_frame_bytes = static_cast<std::size_t>(c.max_frame_mb) << 20;
  so.stream.batch_frames = static_cast<std::size_t>(c.stream_batch_frames);
  so.stream.batch_ms = c.stream_batch_ms;
  so.cors_origins = c.cors_origins;
  so.probes_only = c.role == "worker";
  if (!c.token_file.empty()) {
    auto tokens = std::make_shared<http::Tokens>(http::Tokens::load(c.token_file));
    std::cerr << "fusiond: " << tokens->size() << " tokens from " << c.token_file << "\n";
    so.tokens = std::move(tokens);
  } else if (!http::is_loopback(so.host)) {
    std::cerr << "fusiond: WARNING: listening on " << so.host
              << " WITHOUT AUTHENTICATION: anyone who can reach this address can upload, read\n"
                 "fusiond: WARNING: and delete every scan. Give --token-file FILE, or listen on\n"
                 "fusiond: WARNING: 127.0.0.1 (the default) behind a proxy that authenticates.\n";
  }

  // Signals go to one thread that stops the server; every other thread blocks them.
  sigset_t signals;
  sigemptyset(&signals);
  sigaddset(&signals, SIGINT);
  sigaddset(&signals, SIGTERM);
  pthread_sigmask(SIG_BLOCK, &signals, nullptr);
  signal(SIGPIPE, SIG_IGN);

  store::StoreOptions sto;
  sto.max_attempts = c.max_attempts;
  sto.quarantine_any = c.quarantine_unknown;
  sto.lease_s = c.lease_s;
  sto.s3 = c.s3;
  std::unique_ptr<store::Store> opened = store::open_store(c.data, c.store, c.blobs, sto);
  store::Store& store = *opened;
  store::Recovery rec = store.recover();
  std::cerr << "fusiond: store (" << store.describe() << "): " << rec.requeued
            << " interrupted jobs re-queued, " << rec.failed << " failed after " << c.max_attempts
            << " attempts, " << rec.removed_temporaries << " unfinished temporaries removed\n";
  if (!rec.quarantine.empty())
    std::cerr << "fusiond: WARNING: " << rec.quarantined_dirs << " record directories and "
              << rec.quarantined_files << " frame files had no row in the database; moved to "
              << store.blobs().describe() << "/" << rec.quarantine << " (nothing deleted)\n";
  if (reimport) return reimport_quarantine(store);

  // Only a node that runs jobs opens Vulkan: an api node needs no driver, no GPU and none of
  // the memory a device's context takes (its /readyz does not ask for one).
  std::shared_ptr<gpu::Context> ctx;
  std::string ctx_error;
  if (c.role == "api") {
    ctx_error = "this node's --role api runs no jobs";
    std::cerr << "fusiond: role api: no Vulkan device opened (jobs run on worker nodes)\n";
  } else {
    try {
      gpu::ContextOptions co;
      if (!c.device.empty()) co.device = c.device;
      ctx = gpu::Context::create(co);
      std::cerr << "fusiond: device " << ctx->info().name << " (" << ctx->info().type << ")\n";
    } catch (const std::exception& e) {
      ctx_error = e.what();
      std::cerr << "fusiond: no Vulkan device, scans will fail until restarted with one: "
                << ctx_error << "\n";
    }
  }

  daemon::Metrics metrics;
  // Live fusion needs the node that fuses a scan to also serve its previews and, usually, run
  // its job: only --role all does both.
  if (c.role != "all") c.live.enabled = false;
  daemon::Workers workers(store, ctx, ctx_error, metrics, c.workers, c.live);
  std::unique_ptr<daemon::LiveScans> live =
      c.kinect_replay.empty() ? daemon::LiveScans::libusb(store, &workers)
                              : daemon::LiveScans::replay(store, &workers, c.kinect_replay);
  http::Api api(store, &workers, metrics, ctx, ctx_error);
  api.set_live_scans(live.get());
  api.set_runs_jobs(c.role != "api");
  if (c.web != "none") {
    if (!std::filesystem::is_regular_file(std::filesystem::path(c.web) / "index.html"))
      throw std::invalid_argument("--web: " + c.web + " has no index.html");
    if (!std::filesystem::is_directory(std::filesystem::path(c.web) / "node_modules" / "three"))
      std::cerr << "fusiond: " << c.web << "/node_modules/three is missing (run setup.sh): "
                << "the dashboard's 3D view will not load\n";
    api.set_web_root(c.web);
  }
  http::HttpServer server(api, so);
  server.bind();
  if (c.role != "api") workers.start();
  if (!c.port_file.empty()) {
    std::ofstream(c.port_file + ".tmp") << server.port() << "\n";
    std::rename((c.port_file + ".tmp").c_str(), c.port_file.c_str());
  }
  std::cerr << "fusiond: role " << c.role << ", listening on http://" << so.host << ":"
            << server.port() << "\n";

  std::thread watcher([&] {
    int sig = 0;
    sigwait(&signals, &sig);
    std::cerr << "fusiond: " << (sig == SIGINT ? "SIGINT" : "SIGTERM") << ", stopping\n";
    server.stop();
  });
  server.serve();
  workers.stop();
  // serve() can also end without a signal (a listen error): wake the watcher so it exits.
  pthread_kill(watcher.native_handle(), SIGTERM);
  watcher.join();
  std::cerr << "fusiond: stopped\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return run(argc, argv);
  } catch (const std::invalid_argument& e) {
    std::cerr << "fusiond: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "fusiond: " << e.what() << "\n";
    return 1;
  }
}

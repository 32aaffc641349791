#pragma once
// fusiond inside the test process, on loopback: a store in a fresh folder, one job worker on the
// test's GPU context, the API and its HTTP server on a free port served from a thread, and a
// client of it. The HTTP tests (http, stream, live scan, dashboard) share it, so that each sets
// the daemon up and tears it down in the same order.

#include <httplib.h>

#include <filesystem>
#include <memory>
#include <thread>
#include <utility>

#include "server/http/server.hpp"

namespace fusion::test {

class LoopbackService {
 public:
  LoopbackService() = default;
  LoopbackService(const LoopbackService&) = delete;
  LoopbackService& operator=(const LoopbackService&) = delete;
  ~LoopbackService() { stop(); }

  /// The store in `data_dir` (emptied first; stop() removes it), one job worker on `ctx` (not
  /// started yet) and the API over them, for a test to configure (set_web_root, set_live_scans
  /// with `live`) before start().
  void open(std::filesystem::path data_dir, std::shared_ptr<gpu::Context> ctx,
            daemon::LiveFusionOptions live = {}) {
    dir = std::move(data_dir);
    std::filesystem::remove_all(dir);
    context = ctx;
    live_options = live;
    store = std::make_unique<store::Store>(dir);
    workers = std::make_unique<daemon::Workers>(*store, ctx, "", metrics, 1, live);
    api = std::make_unique<http::Api>(*store, workers.get(), metrics, std::move(ctx), "");
  }

  /// A restart of the daemon on the same store: everything in memory (live fusion included)
  /// is dropped, the store is reopened and recovered, and the service started again.
  void restart(http::ServerOptions options = {}) {
    shut_down();
    store = std::make_unique<store::Store>(dir);
    store->recover();
    workers = std::make_unique<daemon::Workers>(*store, context, "", metrics, 1, live_options);
    api = std::make_unique<http::Api>(*store, workers.get(), metrics, context, "");
    start(options);
  }

  /// Binds the server to a free port of 127.0.0.1 (`options`' host and port are replaced),
  /// starts the worker and the serving thread, and opens `client` on the server (60 s read
  /// timeout).
  void start(http::ServerOptions options = {}) {
    options.host = "127.0.0.1";
    options.port = 0;
    server = std::make_unique<http::HttpServer>(*api, options);
    server->bind();
    workers->start();
    serving = std::thread([this] { server->serve(); });
    client = std::make_unique<httplib::Client>("127.0.0.1", server->port());
    client->set_read_timeout(60, 0);
  }

  /// Stops serving, then the live scans (they queue jobs) and the worker, frees everything in the
  /// reverse order of its making and removes the folder. Safe after a partial open() or start(),
  /// and a second time (the destructor calls it).
  void stop() {
    shut_down();
    if (!dir.empty()) std::filesystem::remove_all(dir);
    dir.clear();
  }

  // Everything but the folder, in the reverse order of its making.
  void shut_down() {
    if (serving.joinable()) {
      server->stop();
      serving.join();
    }
    live.reset();
    if (workers) workers->stop();
    client.reset();
    server.reset();
    api.reset();
    workers.reset();
    store.reset();
  }

  std::filesystem::path dir;  // the store's folder
  std::shared_ptr<gpu::Context> context;
  daemon::LiveFusionOptions live_options;
  daemon::Metrics metrics;
  std::unique_ptr<store::Store> store;
  std::unique_ptr<daemon::Workers> workers;
  std::unique_ptr<daemon::LiveScans> live;  // optional: what the API's /v1/devices serves
  std::unique_ptr<http::Api> api;
  std::unique_ptr<http::HttpServer> server;
  std::thread serving;
  std::unique_ptr<httplib::Client> client;
};

}  // namespace fusion::test

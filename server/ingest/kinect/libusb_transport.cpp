#include "server/ingest/kinect/libusb_transport.hpp"

#include <libusb.h>

#include <array>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <map>
#include <mutex>
#include <thread>
#include <vector>

#include "server/ingest/kinect/stream.hpp"

namespace fusion::ingest::kinect {
namespace {

constexpr int kTransfers = 16, kPacketsPerTransfer = 16;
constexpr int kFallbackSlot = 1920;
constexpr unsigned kControlTimeoutMs = 1000;

std::string usb_error(int code) {
  return std::string(libusb_error_name(code)) + " (" + libusb_strerror(code) + ")";
}

std::uint64_t now_ns() {
  return static_cast<std::uint64_t>(std::chrono::duration_cast<std::chrono::nanoseconds>(
                                        std::chrono::system_clock::now().time_since_epoch())
                                        .count());
}

// One isochronous stream's transfers. Shared between the caller's thread (start, stop) and
// the event thread (callbacks); `mutex` guards active, stopping and the transport's error.
struct IsoStream {
  std::uint8_t endpoint = 0;
  int slot = kFallbackSlot;
  PacketHandler handler;
  std::vector<libusb_transfer*> transfers;
  std::vector<std::vector<std::uint8_t>> buffers;
  int active = 0;  // submitted transfers whose callback has not come back for good
  bool stopping = false;
  std::uint64_t packet_errors = 0;
  std::mutex* mutex = nullptr;
  std::condition_variable* done = nullptr;
  std::string* error = nullptr;
};

class LibusbTransport : public Transport {
 public:
  LibusbTransport() = default;
  ~LibusbTransport() override;

  void open();
  DeviceInfo device() const override { return info_; }
  void control_out(std::span<const std::uint8_t> data) override;
  std::size_t control_in(std::span<std::uint8_t> buffer) override;
  void start_stream(std::uint8_t endpoint, PacketHandler handler) override;
  void stop_stream(std::uint8_t endpoint) override;
  std::string error() const override {
    std::lock_guard lock(mutex_);
    return error_;
  }

 private:
  static void LIBUSB_CALL on_transfer(libusb_transfer* transfer);

  libusb_context* ctx_ = nullptr;
  libusb_device_handle* handle_ = nullptr;
  bool claimed_ = false, detached_ = false;
  DeviceInfo info_;
  std::thread events_;
  std::atomic<bool> running_{false};
  mutable std::mutex mutex_;
  std::condition_variable done_;
  std::string error_;
  std::map<std::uint8_t, std::unique_ptr<IsoStream>> streams_;
};

void LIBUSB_CALL LibusbTransport::on_transfer(libusb_transfer* t) {
  auto* s = static_cast<IsoStream*>(t->user_data);
  if (t->status == LIBUSB_TRANSFER_COMPLETED) {
    for (int i = 0; i < t->num_iso_packets; ++i) {
      const libusb_iso_packet_descriptor& d = t->iso_packet_desc[i];
      if (d.status != LIBUSB_TRANSFER_COMPLETED) {
        ++s->packet_errors;
        continue;
      }
      if (d.actual_length == 0) continue;  // an empty slot: nothing was sent
      const std::uint32_t n = std::min<std::uint32_t>(d.actual_length, d.length);
      s->handler(
          s->endpoint,
          std::span<const std::uint8_t>(t->buffer + static_cast<std::size_t>(i) * s->slot, n),
          now_ns());
    }
  }
  std::lock_guard lock(*s->mutex);
  bool resubmit = !s->stopping && t->status != LIBUSB_TRANSFER_CANCELLED &&
                  t->status != LIBUSB_TRANSFER_NO_DEVICE;
  if (t->status == LIBUSB_TRANSFER_NO_DEVICE && s->error->empty())
    *s->error = "the Kinect was unplugged";
  if (resubmit) {
    const int r = libusb_submit_transfer(t);
    if (r != 0) {
      resubmit = false;
      if (s->error->empty())
        *s->error = r == LIBUSB_ERROR_NO_DEVICE ? "the Kinect was unplugged"
                                                : "resubmitting a transfer failed: " + usb_error(r);
    }
  }
  if (!resubmit) {
    --s->active;
    s->done->notify_all();
  }
}

void LibusbTransport::open() {
  int r = libusb_init(&ctx_);
  if (r != 0) {
    ctx_ = nullptr;
    throw NoDeviceError("no Kinect found: libusb cannot start (" + usb_error(r) +
                        "); in a container pass the bus with --device /dev/bus/usb");
  }
  libusb_device** list = nullptr;
  const ssize_t count = libusb_get_device_list(ctx_, &list);
  if (count < 0)
    throw NoDeviceError("no Kinect found: cannot list USB devices (" +
                        usb_error(static_cast<int>(count)) + ")");
  libusb_device* found = nullptr;
  libusb_device_descriptor desc{};
  for (ssize_t i = 0; i < count && !found; ++i) {
    libusb_device_descriptor d{};
    if (libusb_get_device_descriptor(list[i], &d) != 0) continue;
    if (d.idVendor == kVendorMicrosoft &&
        (d.idProduct == kProductXbox360 || d.idProduct == kProductWindows)) {
      found = libusb_ref_device(list[i]);
      desc = d;
    }
  }
  libusb_free_device_list(list, 1);
  if (!found)
    throw NoDeviceError(
        "no Kinect found: no USB device 045e:02ae (Kinect for Xbox 360) or 045e:02bf (Kinect for "
        "Windows) is connected, or it is not visible here (in a container pass "
        "--device /dev/bus/usb)");
  info_.vendor_id = desc.idVendor;
  info_.product_id = desc.idProduct;
  info_.bcd_device = desc.bcdDevice;
  r = libusb_open(found, &handle_);
  libusb_unref_device(found);
  if (r != 0) {
    handle_ = nullptr;
    std::string hint;
    if (r == LIBUSB_ERROR_ACCESS)
      hint =
          "; no permission: install the udev rule in server/ingest/kinect/README.md or run "
          "as root";
    throw std::runtime_error("cannot open the Kinect: " + usb_error(r) + hint);
  }
  if (desc.iSerialNumber) {
    unsigned char serial[128] = {};
    const int n =
        libusb_get_string_descriptor_ascii(handle_, desc.iSerialNumber, serial, sizeof serial - 1);
    if (n > 0) info_.serial.assign(reinterpret_cast<char*>(serial), static_cast<std::size_t>(n));
  }
  if (libusb_kernel_driver_active(handle_, 0) == 1) {
    r = libusb_detach_kernel_driver(handle_, 0);
    if (r != 0)
      throw std::runtime_error("cannot detach the kernel driver (gspca_kinect) from the Kinect: " +
                               usb_error(r));
    detached_ = true;
  }
  r = libusb_claim_interface(handle_, 0);
  if (r != 0)
    throw std::runtime_error("cannot claim the Kinect's interface 0: " + usb_error(r) +
                             (r == LIBUSB_ERROR_BUSY ? " (another program is using it)" : ""));
  claimed_ = true;
  running_ = true;
  events_ = std::thread([this] {
    while (running_) {
      timeval tv{0, 100000};
      libusb_handle_events_timeout_completed(ctx_, &tv, nullptr);
    }
  });
}

LibusbTransport::~LibusbTransport() {
  std::vector<std::uint8_t> endpoints;
  for (const auto& [ep, s] : streams_) endpoints.push_back(ep);
  for (std::uint8_t ep : endpoints) {
    try {
      stop_stream(ep);
    } catch (...) {
    }
  }
  running_ = false;
  if (ctx_) libusb_interrupt_event_handler(ctx_);
  if (events_.joinable()) events_.join();
  if (claimed_) libusb_release_interface(handle_, 0);
  if (detached_) libusb_attach_kernel_driver(handle_, 0);
  if (handle_) libusb_close(handle_);
  if (ctx_) libusb_exit(ctx_);
}

void LibusbTransport::control_out(std::span<const std::uint8_t> data) {
  const int r =
      libusb_control_transfer(handle_, 0x40, 0, 0, 0, const_cast<unsigned char*>(data.data()),
                              static_cast<std::uint16_t>(data.size()), kControlTimeoutMs);
  if (r < 0) throw std::runtime_error("Kinect control transfer (out) failed: " + usb_error(r));
  if (static_cast<std::size_t>(r) != data.size())
    throw std::runtime_error("Kinect control transfer (out) sent " + std::to_string(r) + " of " +
                             std::to_string(data.size()) + " bytes");
}

std::size_t LibusbTransport::control_in(std::span<std::uint8_t> buffer) {
  const int r =
      libusb_control_transfer(handle_, 0xC0, 0, 0, 0, buffer.data(),
                              static_cast<std::uint16_t>(buffer.size()), kControlTimeoutMs);
  if (r < 0) throw std::runtime_error("Kinect control transfer (in) failed: " + usb_error(r));
  return static_cast<std::size_t>(r);
}

void LibusbTransport::start_stream(std::uint8_t endpoint, PacketHandler handler) {
  if (endpoint != kEndpointVideo && endpoint != kEndpointDepth)
    throw std::invalid_argument("the Kinect streams on endpoints 0x81 and 0x82 only");
  if (streams_.count(endpoint)) throw std::logic_error("stream already running");
  auto s = std::make_unique<IsoStream>();
  s->endpoint = endpoint;
  s->handler = std::move(handler);
  s->mutex = &mutex_;
  s->done = &done_;
  s->error = &error_;
  const int max = libusb_get_max_iso_packet_size(libusb_get_device(handle_), endpoint);
  s->slot = max > 0 ? max : kFallbackSlot;
  for (int i = 0; i < kTransfers; ++i) {
    libusb_transfer* t = libusb_alloc_transfer(kPacketsPerTransfer);
    if (!t) break;
    s->buffers.emplace_back(static_cast<std::size_t>(s->slot) * kPacketsPerTransfer);
    libusb_fill_iso_transfer(t, handle_, endpoint, s->buffers.back().data(),
                             s->slot * kPacketsPerTransfer, kPacketsPerTransfer, &on_transfer,
                             s.get(), 0);
    libusb_set_iso_packet_lengths(t, static_cast<unsigned>(s->slot));
    s->transfers.push_back(t);
  }
  IsoStream* raw = s.get();
  streams_[endpoint] = std::move(s);
  int failure = 0;
  for (libusb_transfer* t : raw->transfers) {
    std::lock_guard lock(mutex_);
    const int r = libusb_submit_transfer(t);
    if (r != 0) {
      failure = r;
      break;
    }
    ++raw->active;
  }
  if (failure != 0 || raw->transfers.size() != kTransfers) {
    stop_stream(endpoint);
    throw std::runtime_error("cannot start the Kinect's isochronous stream " +
                             std::to_string(endpoint) + ": " +
                             (failure ? usb_error(failure) : std::string("out of memory")));
  }
}

void LibusbTransport::stop_stream(std::uint8_t endpoint) {
  const auto it = streams_.find(endpoint);
  if (it == streams_.end()) return;
  IsoStream& s = *it->second;
  std::unique_lock lock(mutex_);
  s.stopping = true;
  for (libusb_transfer* t : s.transfers) libusb_cancel_transfer(t);  // NOT_FOUND: not pending
  // The event thread delivers the cancellations; buffers stay until the last one is back.
  const bool all_back =
      done_.wait_for(lock, std::chrono::seconds(5), [&] { return s.active == 0; });
  lock.unlock();
  if (!all_back) {
    // A transfer still owned by libusb: leak it rather than free memory it may write to.
    static_cast<void>(it->second.release());  // callbacks may still reach it
    streams_.erase(it);
    throw std::runtime_error("the Kinect's transfers did not come back after cancelling");
  }
  for (libusb_transfer* t : s.transfers) libusb_free_transfer(t);
  streams_.erase(it);
}

}  // namespace

std::vector<DeviceInfo> list_libusb_kinects() {
  std::vector<DeviceInfo> found;
  libusb_context* ctx = nullptr;
  if (libusb_init(&ctx) != 0) return found;  // no USB here at all: none attached
  libusb_device** list = nullptr;
  const ssize_t count = libusb_get_device_list(ctx, &list);
  for (ssize_t i = 0; i < count; ++i) {
    libusb_device_descriptor d{};
    if (libusb_get_device_descriptor(list[i], &d) != 0) continue;
    if (d.idVendor == kVendorMicrosoft &&
        (d.idProduct == kProductXbox360 || d.idProduct == kProductWindows))
      found.push_back({d.idVendor, d.idProduct, d.bcdDevice, ""});
  }
  if (count >= 0) libusb_free_device_list(list, 1);
  libusb_exit(ctx);
  return found;
}

std::unique_ptr<Transport> open_libusb_transport() {
  auto t = std::make_unique<LibusbTransport>();
  t->open();
  return t;
}

}  // namespace fusion::ingest::kinect

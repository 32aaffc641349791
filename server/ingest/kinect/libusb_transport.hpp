#pragma once
// The live Transport: a Kinect v1 camera through libusb-1.0. Opening finds the first camera
// (045e:02ae or 045e:02bf), detaches a kernel driver bound to it (Linux gspca_kinect), claims
// interface 0 and starts an event thread. Streams run 16 isochronous transfers of 16 packets
// each (libfreenect's Linux choice), each slot the endpoint's max packet size (1920 when the
// descriptor does not say). Every packet's own status and actual_length are checked; intact
// ones go to the handler and the transfer is resubmitted. Stopping, or the device going away,
// cancels every transfer, and buffers are freed only after the last callback.
//
// Permissions: see server/ingest/kinect/README.md (udev rule, --device /dev/bus/usb).

#include <memory>
#include <vector>

#include "server/ingest/kinect/transport.hpp"

namespace fusion::ingest::kinect {

/// Opens the first Kinect camera on the bus. Throws NoDeviceError ("no Kinect found ...") when
/// there is none (or libusb cannot see the bus at all), std::runtime_error naming the step and
/// libusb's error otherwise (with the udev hint for a permission error).
std::unique_ptr<Transport> open_libusb_transport();

/// The Kinect cameras on the bus (045e:02ae, 045e:02bf), without opening any; empty when there
/// are none or libusb cannot see the bus.
std::vector<DeviceInfo> list_libusb_kinects();

}  // namespace fusion::ingest::kinect

// `fusion`: the offline command line of fusiond.

#include <exception>
#include <iostream>
#include <string>

#include <nlohmann/json.hpp>

#include "gpu/vk/error.hpp"
#include "server/cli/enhance_command.hpp"
#include "server/cli/info.hpp"
#include "server/cli/kinect_commands.hpp"
#include "server/cli/mesh_commands.hpp"
#include "server/cli/reconstruct_command.hpp"
#include "server/cli/upload_command.hpp"
#include "server/pipeline/option_ranges.hpp"

namespace {

void usage(std::ostream& out) {
  out << "usage: fusion <command> [options]\n"
         "commands:\n"
         "  info       the Vulkan device in use and every device seen, as JSON\n"
         "  mesh-info  counts, checks and statistics of a mesh file\n"
         "  convert    convert (and optionally repair) a mesh between formats\n"
         "  reconstruct  track and fuse a TUM or 7-Scenes dataset or a .kcap capture into a\n"
         "             coloured mesh\n"
         "  ate        absolute trajectory error of an estimate against ground truth\n"
         "  enhance    butterfly subdivision and colour equalization of a mesh\n"
         "  capture    record a live Kinect v1 over libusb into a .kcap file\n"
         "  kinect-replay  decode a .kcap capture into a 7-Scenes-style folder\n"
         "  upload     stream a dataset or capture to fusiond, download the mesh\n"
         "  options    the range of every numeric option (request field and flag), as JSON\n"
         "run 'fusion <command> --help' for a command's options\n";
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 2) {
    usage(std::cerr);
    return 2;
  }
  std::string command = argv[1];
  try {
    if (command == "info") return fusion::cli::run_info(argc, argv);
    if (command == "mesh-info") return fusion::cli::run_mesh_info(argc, argv);
    if (command == "convert") return fusion::cli::run_convert(argc, argv);
    if (command == "reconstruct") return fusion::cli::run_reconstruct(argc, argv);
    if (command == "ate") return fusion::cli::run_ate(argc, argv);
    if (command == "enhance") return fusion::cli::run_enhance(argc, argv);
    if (command == "capture") return fusion::cli::run_capture(argc, argv);
    if (command == "kinect-replay") return fusion::cli::run_kinect_replay(argc, argv);
    if (command == "upload") return fusion::cli::run_upload(argc, argv);
    if (command == "options") {
      // The ranges requests and flags are checked against (server/pipeline/option_ranges.hpp).
      nlohmann::json all = nlohmann::json::array();
      for (const auto& r : fusion::pipeline::ranges::kAll)
        all.push_back({{"field", r.field},
                       {"flag", r.flag},
                       {"min", r.min},
                       {"max", r.max},
                       {"min_exclusive", r.min_exclusive},
                       {"integer", r.integer}});
      std::cout << nlohmann::json{{"options", all}}.dump(2) << "\n";
      return 0;
    }
    if (command == "-h" || command == "--help" || command == "help") {
      usage(std::cout);
      return 0;
    }
    std::cerr << "fusion: unknown command '" << command << "'\n";
    usage(std::cerr);
    return 2;
  } catch (const fusion::gpu::Error& e) {
    std::cerr << "fusion " << command << ": GPU error: " << e.what() << "\n";
    return 1;
  } catch (const std::exception& e) {
    std::cerr << "fusion " << command << ": " << e.what() << "\n";
    return 1;
  }
}

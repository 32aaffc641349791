#pragma once
// `fusion upload`: streams a TUM or 7-Scenes folder or a .kcap capture to a fusiond
// (POST /v1/scans, then one POST /v1/scans/{id}/stream in the format of proto/frame-stream.md),
// finishes the scan, follows its progress and downloads the mesh.

namespace fusion::cli {

int run_upload(int argc, char** argv);

}  // namespace fusion::cli

// Store::reimport_quarantine(): quarantined scans back into the store, as far as their blobs
// describe them (blob_meta.hpp). Blobs are copied back to their own keys before the rows that
// make them part of a scan are committed, and leave the quarantine only after: a crash midway
// leaves copies that the next recover() quarantines again and the next re-import skips.

#include <algorithm>
#include <map>
#include <set>

#include "server/store/blob_meta.hpp"
#include "server/store/store.hpp"

namespace fusion::store {
namespace {

// One quarantined frame: its files' names within frames/ and its metadata.
struct QuarantinedFrame {
  std::string depth, color, meta;
  nlohmann::json info;  // the parsed metadata; null when missing or unreadable
  std::int64_t order = 0;
};

bool ends_with(const std::string& s, const std::string& end) {
  return s.size() >= end.size() && s.compare(s.size() - end.size(), end.size(), end) == 0;
}

// The frames under `frames` (a quarantined scan's frames/ prefix), by token.
std::map<std::string, QuarantinedFrame> read_frames(const BlobStore& blobs,
                                                    const std::string& frames,
                                                    const std::vector<std::string>& keys) {
  std::map<std::string, QuarantinedFrame> out;
  for (const std::string& key : keys) {
    if (key.rfind(frames, 0) != 0 || key.find('/', frames.size()) != std::string::npos) continue;
    const std::string name = key.substr(frames.size());
    QuarantinedFrame& f = out[frame_token(name)];
    if (ends_with(name, kFrameMetaSuffix))
      f.meta = name;
    else if (name.find(".depth.") != std::string::npos)
      f.depth = name;
    else if (name.find(".color.") != std::string::npos)
      f.color = name;
  }
  for (auto& [token, f] : out) {
    if (f.meta.empty()) continue;
    f.info = nlohmann::json::parse(blobs.read(frames + f.meta), nullptr, false);
    if (f.info.is_discarded() || !f.info.is_object() || !f.info.contains("order") ||
        !f.info["order"].is_number_integer() || !f.info.contains("timestamp") ||
        !f.info["timestamp"].is_number()) {
      f.info = nullptr;
      continue;
    }
    f.order = f.info["order"].get<std::int64_t>();
  }
  return out;
}

// Whether the metadata names exactly the images that are there.
bool whole(const QuarantinedFrame& f) {
  if (f.info.is_null() || f.depth.empty()) return false;
  if (f.info.value("depth", std::string()) != f.depth) return false;
  return f.info.value("color", std::string()) == f.color;
}

}  // namespace

std::vector<Reimported> Store::reimport_quarantine() {
  std::vector<Reimported> out;
  std::vector<std::string> stamps = blobs_->children("quarantine/");
  std::sort(stamps.begin(), stamps.end());
  for (const std::string& stamp : stamps) {
    const std::string q = "quarantine/" + stamp;
    for (const std::string& id : blobs_->children(q + "/meshes/")) {
      Reimported r{q, Kind::Mesh, id};
      r.left = static_cast<int>(blobs_->list(q + "/meshes/" + id + "/").size());
      r.note = "mesh jobs are not re-imported: submit its input (" + q + "/meshes/" + id +
               "/input.*) again with POST /v1/meshes";
      if (r.left > 0) out.push_back(r);
    }
    for (const std::string& id : blobs_->children(q + "/scans/")) {
      const std::string from = q + "/scans/" + id + "/";
      const std::vector<std::string> keys = blobs_->list(from);
      if (keys.empty()) continue;  // emptied by an earlier re-import
      Reimported r{q, Kind::Scan, id};
      r.left = static_cast<int>(keys.size());
      if (!valid_id(id)) {
        r.note = "'" + id + "' is not a record id";
        out.push_back(r);
        continue;
      }
      std::optional<Record> row = records_->find(id);
      const std::string spec_key = from + kScanMetaName;
      const bool has_spec = std::find(keys.begin(), keys.end(), spec_key) != keys.end();
      if (!row && !has_spec) {
        r.note = "no row and no scan.json (stored before fusiond kept one): create the scan "
                 "again with POST /v1/scans and upload its frames from " + from + "frames/";
        out.push_back(r);
        continue;
      }
      if (!row) {
        const nlohmann::json meta =
            nlohmann::json::parse(blobs_->read(spec_key), nullptr, false);
        if (meta.is_discarded() || !meta.is_object() || !meta.contains("spec") ||
            !meta["spec"].is_object()) {
          r.note = spec_key + " is not a scan description: create the scan again with POST "
                   "/v1/scans and upload its frames from " + from + "frames/";
          out.push_back(r);
          continue;
        }
        Record scan;
        scan.id = id;
        scan.kind = Kind::Scan;
        scan.name = meta.value("name", std::string());
        scan.state = kReceiving;
        scan.spec = meta["spec"];
        scan.created = meta.value("created", now_s());
        scan.updated = now_s();
        blobs_->put(record_prefix(Kind::Scan, id) + kScanMetaName, blobs_->read(spec_key));
        records_->insert(scan);
        blobs_->remove(spec_key);
        --r.left;
        r.recreated = true;
        row = scan;
      } else if (has_spec) {
        blobs_->remove(spec_key);  // the row is there: the copy in the store is the same
        --r.left;
      }
      if (row->kind != Kind::Scan || row->state != kReceiving) {
        r.note = std::string("the ") + kind_name(row->kind) + " with this id is " +
                 state_name(row->state) +
                 ": frames are added back only to a receiving scan; create a new scan with "
                 "POST /v1/scans and upload the frames from " + from + "frames/";
        out.push_back(r);
        continue;
      }
      const std::string frames = from + "frames/";
      std::set<std::string> present;  // tokens the scan's rows name already
      for (const FrameRow& f : records_->frames(id)) present.insert(frame_token(f.depth_name));
      std::vector<std::pair<std::string, QuarantinedFrame>> todo;
      int incomplete = 0;
      for (auto& [token, f] : read_frames(*blobs_, frames, keys)) {
        if (present.count(token)) {
          // Copied back by an interrupted re-import whose rows were committed: a duplicate of
          // what the store holds (removed once the store's own copy is seen).
          for (const std::string* n : {&f.depth, &f.color, &f.meta}) {
            if (n->empty() || !blobs_->exists(frame_key(id, *n))) continue;
            blobs_->remove(frames + *n);
            --r.left;
          }
        } else if (whole(f)) {
          todo.emplace_back(token, std::move(f));
        } else {
          ++incomplete;
        }
      }
      std::sort(todo.begin(), todo.end(),
                [](const auto& a, const auto& b) { return a.second.order < b.second.order; });
      constexpr std::size_t kBatch = 32;
      for (std::size_t at = 0; at < todo.size(); at += kBatch) {
        const std::size_t end = std::min(todo.size(), at + kBatch);
        std::vector<std::string> bytes, names;
        std::vector<FrameRow> rows;
        for (std::size_t i = at; i < end; ++i) {
          const QuarantinedFrame& f = todo[i].second;
          FrameRow row;
          row.timestamp = f.info["timestamp"].get<double>();
          if (f.info.contains("pose") && !f.info["pose"].is_null())
            row.pose = f.info["pose"].get<proto::Pose>();
          row.depth_name = f.depth;
          row.color_name = f.color;
          rows.push_back(row);
          for (const std::string* n : {&f.depth, &f.color, &f.meta}) {
            if (n->empty()) continue;
            names.push_back(*n);
            bytes.push_back(blobs_->read(frames + *n));
          }
        }
        std::vector<std::pair<std::string, std::string_view>> batch;
        for (std::size_t i = 0; i < names.size(); ++i)
          batch.emplace_back(frame_key(id, names[i]), bytes[i]);
        blobs_->put_batch(batch);
        records_->add_frames(id, rows);
        for (const std::string& n : names) blobs_->remove(frames + n);
        r.frames += static_cast<int>(rows.size());
        r.left -= static_cast<int>(names.size());
      }
      if (incomplete > 0)
        r.note = std::to_string(incomplete) +
                 " frames without complete metadata (stored before fusiond kept it, or a part "
                 "is missing) stay in " + frames + ": upload them again to add them";
      else if (r.left > 0)
        r.note = "the scan's other files (outputs) stay in " + from;
      out.push_back(r);
    }
  }
  return out;
}

}  // namespace fusion::store

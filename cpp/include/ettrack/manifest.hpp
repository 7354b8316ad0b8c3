// An ettrack-export folder's manifest.json, read and checked as runtime/manifest.py does.
#pragma once

#include <filesystem>
#include <map>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace ettrack {

// The tracker constants (docs/spec.md, "Constants"): the export's own, never an input.
struct TrackerConstants {
    int template_size = 127;
    int search_size = 256;
    int small_search_size = 288;
    double small_target_ratio = 0.004;
    int stride = 16;
    double context_amount = 0.5;
    double penalty_k = 0.007;
    double window_influence = 0.225;
    double lr = 0.616;
    double min_size = 10.0;

    // Side of the score map for a search crop of search_size: round(search_size / stride), halves to even.
    int score_size(int search_size) const;
};

// One tensor as the manifest declares it; a symbolic dimension has no value (its text is kept in `symbol`).
struct TensorSpec {
    struct Dim {
        std::optional<long long> value;
        std::string symbol;
    };
    std::string name;
    std::string dtype;
    std::vector<Dim> shape;
    std::string layout;
};

struct GraphSpec {
    std::string file;
    std::string sha256;
    std::vector<TensorSpec> inputs;
    std::vector<TensorSpec> outputs;
};

// The lost-target signal's thresholds on the score (common/params.py StatusParams with quantity "score"): `lost`
// after `frames` updates in a row below lost_below, `tracking` again after `frames` at or above track_above.
// These defaults (0.2's rule) are for an export that records no thresholds of its own.
struct StatusParams {
    double lost_below = 0.85;
    double track_above = 0.95;
    int frames = 3;
};

struct Manifest {
    std::string export_id;
    GraphSpec template_graph;
    GraphSpec search_graph;
    std::string color;  // channel order of the uint8 pixels the graphs take: "bgr" or "rgb"
    int template_size = 0;
    std::vector<int> search_sizes;
    int stride = 0;
    TrackerConstants params;
    std::optional<std::string> weights_note;  // what the exported checkpoint says of itself
    // precision variant -> (template, search); "fp32" is always there
    std::map<std::string, std::pair<GraphSpec, GraphSpec>> variants;
    // The status thresholds the export records for its weights ("status"), if any, and the quantity they read.
    std::optional<StatusParams> status;
    std::string status_quantity = "score";

    // What a tracker runs with when its caller gives no thresholds: the recorded ones, else StatusParams().
    // ErrorKind::Unavailable when they are for a quantity other than "score": only the Python runtime computes it.
    StatusParams default_status() const;

    // The graphs of a variant ("fp32", "int8"); ErrorKind::Unavailable when the export has none.
    const std::pair<GraphSpec, GraphSpec>& graphs_for(const std::string& variant) const;
};

// Read and check dir/manifest.json; with verify_files also the graph files of `variant` (present, sha256).
// Every problem is an ettrack::Error of kind ModelFile (Unavailable for a variant the export lacks).
Manifest load_manifest(const std::filesystem::path& dir, bool verify_files = true,
                       const std::string& variant = "fp32");

// Lower-case hex SHA-256 of a file's bytes (ErrorKind::ModelFile when it cannot be read).
std::string sha256_file(const std::filesystem::path& path);

}  // namespace ettrack

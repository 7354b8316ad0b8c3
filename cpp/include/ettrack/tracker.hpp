// The E.T.Track tracker on OpenVINO: Tracker (one target) and MultiTracker (K targets), as runtime/tracker.py.
//
// In the spirit of cv::TrackerNano: a Params struct, init(frame, box), update(frame). Frames are OpenCV's
// BGR (gray, BGRA and 16-bit are converted). The steps follow docs/spec.md, "Init" and "Track step", in
// double precision and in the Python runtime's order of operations, so the boxes equal its boxes on the
// same OpenVINO graphs.
#pragma once

#include <filesystem>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include <opencv2/core.hpp>

#include "ettrack/errors.hpp"
#include "ettrack/manifest.hpp"

namespace ettrack {

enum class Status { Tracking, Uncertain, Lost };
const char* to_string(Status status);  // "tracking", "uncertain", "lost"

// One target's outcome for one frame: box (x, y, w, h) in pixels, confidence in [0, 1], status.
struct TrackResult {
    cv::Rect2d box;
    double score = 0.0;
    Status status = Status::Tracking;
};

// Where the last update spent its time: crops, the search graph, decoding.
struct StepTiming {
    double pre_s = 0.0;
    double network_s = 0.0;
    double post_s = 0.0;
};

class MultiTracker {
public:
    struct Params {
        std::string precision = "fp32";  // "fp32", "bf16" (CPUs with native bf16) or "int8" (export --int8)
        int threads = 0;                 // inference threads; 0: OpenVINO's choice
        // The lost-target thresholds (StatusParams, manifest.hpp); none: the export's recorded ones, else the
        // defaults (Manifest::default_status). Thresholds given replace the whole record.
        std::optional<StatusParams> status;
    };

    // Opens an ettrack-export folder: manifest checks, graphs read and compiled. Throws ettrack::Error.
    explicit MultiTracker(const std::filesystem::path& export_dir, const Params& params);
    explicit MultiTracker(const std::filesystem::path& export_dir);
    ~MultiTracker();
    MultiTracker(MultiTracker&&) noexcept;
    MultiTracker& operator=(MultiTracker&&) noexcept;

    // Start tracking `boxes` on `frame`; replaces any earlier targets.
    void init(const cv::Mat& frame, const std::vector<cv::Rect2d>& boxes);
    // One result per target, in init order: one batched search call per search size.
    std::vector<TrackResult> update(const cv::Mat& frame);

    const Manifest& manifest() const;
    const TrackerConstants& constants() const;
    std::vector<int> search_sizes() const;  // per target: 256, or 288 for small targets
    int num_targets() const;
    StepTiming last_timing() const;
    const StatusParams& status_params() const;  // the thresholds in use (given, or the export's)

private:
    struct Impl;
    std::unique_ptr<Impl> impl_;
};

class Tracker {
public:
    using Params = MultiTracker::Params;
    explicit Tracker(const std::filesystem::path& export_dir, const Params& params = Params());

    void init(const cv::Mat& frame, const cv::Rect2d& box);
    TrackResult update(const cv::Mat& frame);

    const Manifest& manifest() const { return multi_.manifest(); }
    int search_size() const { return multi_.search_sizes().at(0); }
    StepTiming last_timing() const { return multi_.last_timing(); }
    const StatusParams& status_params() const { return multi_.status_params(); }

private:
    MultiTracker multi_;
};

}  // namespace ettrack

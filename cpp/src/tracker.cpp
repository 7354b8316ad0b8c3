// MultiTracker / Tracker: the frame's path through the runtime, in the order of runtime/tracker.py.
#include "ettrack/tracker.hpp"

#include <algorithm>
#include <chrono>
#include <map>
#include <set>

#include <opencv2/imgproc.hpp>

#include "ettrack/boxes.hpp"
#include "crop.hpp"
#include "openvino_graphs.hpp"
#include "status.hpp"
#include "track_math.hpp"

namespace ettrack {

using detail::Vec2;

namespace {

double now_s() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// Validate a frame and bring it to HxWx3 uint8 BGR (runtime/sources.py to_bgr).
cv::Mat prepare_frame(const cv::Mat& frame) {
    if (frame.empty()) throw Error(ErrorKind::Input, "empty frame");
    const int ch = frame.channels();
    if (ch != 1 && ch != 3 && ch != 4)
        throw Error(ErrorKind::Input, "a frame must have 1, 3 or 4 channels, got " + std::to_string(ch));
    cv::Mat f = frame;
    if (f.depth() == CV_16U) {
        cv::Mat exact(f.size(), CV_MAKETYPE(CV_8U, ch));  // frame >> 8, as to_bgr
        for (int r = 0; r < f.rows; ++r) {
            const auto* src = f.ptr<std::uint16_t>(r);
            auto* dst = exact.ptr<std::uint8_t>(r);
            for (int i = 0; i < f.cols * ch; ++i) dst[i] = static_cast<std::uint8_t>(src[i] >> 8);
        }
        f = exact;
    } else if (f.depth() != CV_8U) {
        throw Error(ErrorKind::Input, "frames must be uint8 (or uint16) images");
    }
    if (ch == 1) {
        cv::Mat bgr;
        cv::cvtColor(f, bgr, cv::COLOR_GRAY2BGR);
        return bgr;
    }
    if (ch == 4) {
        cv::Mat bgr;
        cv::cvtColor(f, bgr, cv::COLOR_BGRA2BGR);
        return bgr;
    }
    return f.isContinuous() ? f : f.clone();
}

// The caller's parameters with their status thresholds checked (ErrorKind::Input), before any graph is compiled.
const MultiTracker::Params& checked(const MultiTracker::Params& p) {
    const std::string problem = p.status ? detail::status_problem(*p.status) : "";
    if (!problem.empty()) throw Error(ErrorKind::Input, problem);
    return p;
}

}  // namespace

struct MultiTracker::Impl {
    detail::OpenVINOGraphs graphs;
    Params params;
    StatusParams status_params;  // params.status, else the export's (Manifest::default_status)
    bool flip = false;  // the graphs take RGB: crops are flipped after cropping, as the Python runtime does
    std::vector<Vec2> center, size;
    std::vector<int> instance;
    std::vector<float> features;  // (K, 96, 8, 8)
    size_t feature_len = 0;
    std::array<double, 3> pad{};
    bool initialised = false;
    std::vector<detail::StatusFilter> status;
    std::map<int, std::pair<std::vector<double>, std::vector<double>>> geometry;  // size -> window, grid
    StepTiming timing;
    std::vector<unsigned char> buffer;

    Impl(const std::filesystem::path& dir, const Params& p)
        : graphs(dir, p.precision, p.threads),
          params(p),
          status_params(p.status ? *p.status : graphs.manifest().default_status()) {
        flip = graphs.manifest().color != "bgr";
        feature_len = 1;
        for (size_t d : graphs.feature_shape()) feature_len *= d;
    }

    const TrackerConstants& c() const { return graphs.manifest().params; }

    const std::pair<std::vector<double>, std::vector<double>>& window_and_grid(int inst) {
        auto it = geometry.find(inst);
        if (it == geometry.end()) {
            const int s = c().score_size(inst);
            it = geometry.emplace(inst, std::make_pair(detail::hann_window(s), detail::score_grid(s, inst, c().stride)))
                     .first;
        }
        return it->second;
    }

    // Crops of the targets `idx` into one (N, out, out, 3) batch in the graphs' channel order.
    const unsigned char* crops(const cv::Mat& frame, const std::vector<size_t>& idx,
                               const std::vector<std::int64_t>& sides, int out) {
        const size_t one = static_cast<size_t>(out) * out * 3;
        buffer.resize(one * idx.size());
        for (size_t j = 0; j < idx.size(); ++j) {
            cv::Mat view(out, out, CV_8UC3, buffer.data() + j * one);
            detail::crop_patch(frame, center[idx[j]].x, center[idx[j]].y, sides[j], out, pad, view);
            if (flip) cv::cvtColor(view.clone(), view, cv::COLOR_BGR2RGB);
        }
        return buffer.data();
    }
};

MultiTracker::MultiTracker(const std::filesystem::path& export_dir, const Params& params)
    : impl_(std::make_unique<Impl>(export_dir, checked(params))) {}
MultiTracker::MultiTracker(const std::filesystem::path& export_dir) : MultiTracker(export_dir, Params()) {}
MultiTracker::~MultiTracker() = default;
MultiTracker::MultiTracker(MultiTracker&&) noexcept = default;
MultiTracker& MultiTracker::operator=(MultiTracker&&) noexcept = default;

void MultiTracker::init(const cv::Mat& input, const std::vector<cv::Rect2d>& boxes) {
    Impl& m = *impl_;
    const cv::Mat frame = prepare_frame(input);
    const int w = frame.cols, h = frame.rows;
    if (boxes.empty()) throw Error(ErrorKind::Input, "at least one box is needed to start tracking");
    const TrackerConstants& p = m.c();
    std::vector<Vec2> center, size;
    std::vector<int> instance;
    std::vector<std::int64_t> sides;
    for (const auto& b : boxes) {
        const cv::Rect2d v = validate_box(b, w, h);
        center.push_back({v.x + v.width / 2, v.y + v.height / 2});
        size.push_back({v.width, v.height});
        instance.push_back(detail::is_small_target(v.width, v.height, w, h, p.small_target_ratio) ? p.small_search_size
                                                                                                   : p.search_size);
        sides.push_back(detail::template_side(size.back(), p.context_amount));
    }
    m.pad = detail::channel_means(frame);
    m.center = center;  // crops() reads the centres
    std::vector<size_t> all(boxes.size());
    for (size_t k = 0; k < all.size(); ++k) all[k] = k;
    const unsigned char* batch = m.crops(frame, all, sides, p.template_size);
    m.features = m.graphs.template_features(batch, boxes.size());
    m.size = size;
    m.instance = instance;
    m.status.assign(boxes.size(), detail::StatusFilter(m.status_params));
    m.initialised = true;
}

std::vector<TrackResult> MultiTracker::update(const cv::Mat& input) {
    Impl& m = *impl_;
    if (!m.initialised) throw Error(ErrorKind::Input, "call init() before update()");
    double t0 = now_s();
    const cv::Mat frame = prepare_frame(input);
    const double w = frame.cols, h = frame.rows;
    const TrackerConstants& p = m.c();
    const size_t k_all = m.center.size();
    std::vector<double> scores(k_all, 0.0);
    StepTiming timing;
    std::vector<float> cls, reg, feats;
    for (int inst : std::set<int>(m.instance.begin(), m.instance.end())) {  // ascending, as np.unique
        std::vector<size_t> idx;
        for (size_t k = 0; k < k_all; ++k)
            if (m.instance[k] == inst) idx.push_back(k);
        std::vector<double> scale(idx.size());
        std::vector<std::int64_t> sides(idx.size());
        feats.resize(idx.size() * m.feature_len);
        for (size_t j = 0; j < idx.size(); ++j) {
            const auto g = detail::search_geometry(m.size[idx[j]], p, inst);
            scale[j] = g.scale, sides[j] = g.side;
            std::copy_n(m.features.data() + idx[j] * m.feature_len, m.feature_len, feats.data() + j * m.feature_len);
        }
        const unsigned char* batch = m.crops(frame, idx, sides, inst);
        const double t1 = now_s();
        m.graphs.search_maps(feats.data(), batch, idx.size(), inst, cls, reg);
        const double t2 = now_s();
        const auto& [window, grid] = m.window_and_grid(inst);
        const int s = p.score_size(inst);
        const size_t cells = static_cast<size_t>(s) * s;
        for (size_t j = 0; j < idx.size(); ++j) {
            const size_t k = idx[j];
            const auto out = detail::track_step(cls.data() + j * cells, reg.data() + j * 4 * cells, s, m.center[k],
                                                m.size[k], scale[j], window, grid, inst, w, h, p);
            m.center[k] = out.center, m.size[k] = out.size, scores[k] = out.score;
        }
        const double t3 = now_s();
        timing.pre_s += t1 - t0, timing.network_s += t2 - t1, timing.post_s += t3 - t2;
        t0 = t3;
    }
    std::vector<TrackResult> results(k_all);
    for (size_t k = 0; k < k_all; ++k) {
        const Vec2 c = m.center[k], sz = m.size[k];
        results[k].box = {detail::np_maximum(0.0, c.x - sz.x / 2), detail::np_maximum(0.0, c.y - sz.y / 2), sz.x, sz.y};
        results[k].score = scores[k];
        results[k].status = m.status[k].update(scores[k]);
    }
    timing.post_s += now_s() - t0;
    m.timing = timing;
    return results;
}

const Manifest& MultiTracker::manifest() const { return impl_->graphs.manifest(); }
const TrackerConstants& MultiTracker::constants() const { return impl_->c(); }
std::vector<int> MultiTracker::search_sizes() const { return impl_->instance; }
int MultiTracker::num_targets() const { return static_cast<int>(impl_->center.size()); }
StepTiming MultiTracker::last_timing() const { return impl_->timing; }
const StatusParams& MultiTracker::status_params() const { return impl_->status_params; }

Tracker::Tracker(const std::filesystem::path& export_dir, const Params& params) : multi_(export_dir, params) {}

void Tracker::init(const cv::Mat& frame, const cv::Rect2d& box) { multi_.init(frame, {box}); }

TrackResult Tracker::update(const cv::Mat& frame) { return multi_.update(frame).at(0); }

}  // namespace ettrack

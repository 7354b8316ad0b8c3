// ettrack-track-cpp --onnx DIR INPUT: the C++ twin of ettrack-track (runtime/cli.py) on OpenVINO.
//
// The same INPUT (video file, image folder or OTB sequence folder, camera index, stream URL with the
// newest-frame reader), the same options, box file, JSON records and end line. Exit codes: 0 done; 2 bad
// input (one line, no partial output); 3 the input ended early (the results so far are written); 130 Ctrl-C.
#include <algorithm>
#include <atomic>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>
#include <opencv2/core/utils/logger.hpp>

#include "ettrack/boxes.hpp"
#include "ettrack/tracker.hpp"
#include "sources.hpp"

namespace fs = std::filesystem;
using ettrack::Error;
using ettrack::ErrorKind;

namespace {

constexpr const char* kProg = "ettrack-track-cpp";
std::atomic<bool> g_interrupted{false};

const char* kUsage =
    "Usage: ettrack-track-cpp --onnx DIR INPUT [options]\n"
    "\n"
    "Track the object(s) in INPUT: a video file, an image folder (or an OTB sequence folder), a camera index or a\n"
    "stream URL (rtsp://, http://, https://, udp://), on OpenVINO.\n"
    "\n"
    "  --onnx DIR            folder written by ettrack-export (manifest.json, template.onnx, search.onnx)\n"
    "  --bbox x,y,w,h        initial box on the first frame; repeat for several targets\n"
    "  --init-file FILE      ground-truth file whose first line is the initial box (OTB/GOT-10k/VOT)\n"
    "  --output FILE         boxes, one line per frame: x,y,w,h (several targets: x1,y1,w1,h1,x2,... on one line)\n"
    "  --json FILE           JSON Lines, one record per frame: frame, boxes, scores, time_ms, statuses\n"
    "  --threads N           inference threads (default: OpenVINO's choice)\n"
    "  --precision P         fp32 (default), bf16 (CPUs with AMX-BF16 or AVX512-BF16) or int8 (export --int8)\n"
    "  --max-frames N        stop after this many frames\n"
    "  --realtime / --every-frame  newest frame (default for cameras and URLs) or every frame\n"
    "  --open-timeout S      give up opening a stream URL after this long (default 5)\n"
    "  --read-timeout S      a stream that delivers no frame for this long has ended (default 5)\n"
    "  --lost-below X, --track-above X, --status-frames N   the lost-target status thresholds; each one given\n"
    "                        replaces only its own value of the export's recorded ones (else 0.85, 0.95, 3)\n"
    "  --timing              print where an update spends its time (crops, network, decoding) on stderr\n"
    "  --no-progress         accepted for ettrack-track's command lines (there is no progress bar)\n";

struct Options {
    fs::path onnx;
    std::string input;
    std::vector<std::string> bboxes;
    std::optional<fs::path> init_file, output, json;
    int threads = 0;
    std::string precision = "fp32";
    long max_frames = -1;
    std::optional<bool> realtime;
    double open_timeout = 5.0, read_timeout = 5.0;
    std::optional<double> lost_below, track_above;  // the status options given (status_over in runtime/cli_options.py)
    std::optional<int> status_frames;
    bool timing = false;
};

// A whole number in [min, max]; strtol saturates at LONG_MAX with ERANGE on overflow, which is refused too (an int
// option would otherwise wrap: 99999999999 as --status-frames became a negative run length).
long parse_int(const std::string& opt, const std::string& v, long min, long max) {
    char* end = nullptr;
    errno = 0;
    const long n = std::strtol(v.c_str(), &end, 10);
    if (v.empty() || *end != '\0' || errno == ERANGE || n < min || n > max)
        throw Error(ErrorKind::Input, "invalid value for " + opt + ": '" + v + "' is not a whole number from " +
                                          std::to_string(min) + " to " + std::to_string(max));
    return n;
}

int parse_int32(const std::string& opt, const std::string& v, int min) {
    return static_cast<int>(parse_int(opt, v, min, std::numeric_limits<int>::max()));
}

double parse_real(const std::string& opt, const std::string& v, double lo, double hi) {
    char* end = nullptr;
    const double x = std::strtod(v.c_str(), &end);
    if (v.empty() || *end != '\0' || !std::isfinite(x) || x < lo || x > hi)
        throw Error(ErrorKind::Input, "invalid value for " + opt + ": '" + v + "' is not a number in range");
    return x;
}

Options parse_args(int argc, char** argv) {
    Options o;
    bool have_onnx = false;
    for (int i = 1; i < argc; ++i) {
        std::string a = argv[i];
        std::string value;
        bool inline_value = false;
        if (a.rfind("--", 0) == 0 && a.find('=') != std::string::npos) {
            value = a.substr(a.find('=') + 1);
            a = a.substr(0, a.find('='));
            inline_value = true;
        }
        const auto arg = [&]() -> std::string {
            if (inline_value) return value;
            if (i + 1 >= argc) throw Error(ErrorKind::Input, "option " + a + " requires an argument");
            return argv[++i];
        };
        if (a == "-h" || a == "--help") {
            std::cout << kUsage;
            std::exit(0);
        } else if (a == "--onnx") {
            o.onnx = arg(), have_onnx = true;
        } else if (a == "--bbox") {
            o.bboxes.push_back(arg());
        } else if (a == "--init-file") {
            o.init_file = fs::path(arg());
        } else if (a == "--output") {
            o.output = fs::path(arg());
        } else if (a == "--json") {
            o.json = fs::path(arg());
        } else if (a == "--threads") {
            o.threads = parse_int32(a, arg(), 1);
        } else if (a == "--precision") {
            o.precision = arg();
            if (o.precision != "fp32" && o.precision != "bf16" && o.precision != "int8")
                throw Error(ErrorKind::Input, "invalid value for --precision: '" + o.precision +
                                                  "' is not one of 'fp32', 'int8', 'bf16'");
        } else if (a == "--max-frames") {
            o.max_frames = parse_int(a, arg(), 1, std::numeric_limits<long>::max());
        } else if (a == "--realtime") {
            o.realtime = true;
        } else if (a == "--every-frame") {
            o.realtime = false;
        } else if (a == "--open-timeout") {
            o.open_timeout = parse_real(a, arg(), 1e-9, 1e9);
        } else if (a == "--read-timeout") {
            o.read_timeout = parse_real(a, arg(), 1e-9, 1e9);
        } else if (a == "--lost-below") {
            o.lost_below = parse_real(a, arg(), -HUGE_VAL, HUGE_VAL);
        } else if (a == "--track-above") {
            o.track_above = parse_real(a, arg(), -HUGE_VAL, HUGE_VAL);
        } else if (a == "--status-frames") {
            o.status_frames = parse_int32(a, arg(), 1);
        } else if (a == "--timing") {
            o.timing = true;
        } else if (a == "--no-progress") {
        } else if (a.size() > 1 && a[0] == '-' && !(a.size() > 1 && std::isdigit(static_cast<unsigned char>(a[1])))) {
            throw Error(ErrorKind::Input, "no such option: " + a + " (" + kProg + " --help lists them)");
        } else if (o.input.empty()) {
            o.input = argv[i];
        } else {
            throw Error(ErrorKind::Input, "got an extra argument '" + std::string(argv[i]) + "' (one INPUT only)");
        }
    }
    if (!have_onnx) throw Error(ErrorKind::Input, "missing option --onnx DIR (" + std::string(kProg) + " --help)");
    if (o.input.empty()) throw Error(ErrorKind::Input, "missing argument INPUT (" + std::string(kProg) + " --help)");
    return o;
}

// The export's recorded thresholds with the status options given in their place, as ettrack-track's status_over;
// none given: nullopt (the tracker takes the record). A non-score record is refused either way (the options keep
// its quantity, which only the Python runtime computes); the tracker checks the combined values.
std::optional<ettrack::StatusParams> status_over(const Options& o) {
    ettrack::StatusParams s = ettrack::load_manifest(o.onnx, false).default_status();
    if (!o.lost_below && !o.track_above && !o.status_frames) return std::nullopt;
    s.lost_below = o.lost_below.value_or(s.lost_below);
    s.track_above = o.track_above.value_or(s.track_above);
    s.frames = o.status_frames.value_or(s.frames);
    return s;
}

// Boxes from --bbox (repeatable) or --init-file, else the sequence folder's own ground-truth file.
std::vector<cv::Rect2d> initial_boxes(const Options& o) {
    if (!o.bboxes.empty() && o.init_file) throw Error(ErrorKind::Input, "give either --bbox or --init-file, not both");
    std::vector<cv::Rect2d> boxes;
    if (!o.bboxes.empty()) {
        for (const auto& b : o.bboxes) boxes.push_back(ettrack::parse_box(b));
        return boxes;
    }
    if (o.init_file) return {ettrack::read_init_file(*o.init_file)};
    if (const auto found = ettrack::find_ground_truth(o.input)) return {ettrack::read_init_file(*found)};
    throw Error(ErrorKind::Input, "no initial box: give --bbox x,y,w,h or --init-file FILE");
}

std::string fmt4(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.4f", v);
    return std::string(buf) == "-0.0000" ? "0.0000" : buf;
}

// Python's round(v, digits), non-finite as null (plain JSON has no NaN).
nlohmann::ordered_json num(double v, int digits) {
    if (!std::isfinite(v)) return nullptr;
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.*f", digits, v);
    return std::strtod(buf, nullptr);
}

// A text output written line by line and flushed, so a crash or Ctrl-C keeps every finished frame.
class LineWriter {
public:
    explicit LineWriter(const fs::path& path) : path_(path) {
        std::error_code ec;
        if (path.has_parent_path()) fs::create_directories(path.parent_path(), ec);
        if (ec) throw Error(ErrorKind::Input, "cannot create folder " + path.parent_path().string() + " for output " +
                                                  path.string() + ": " + ec.message());
        out_.open(path, std::ios::out | std::ios::trunc | std::ios::binary);
        if (!out_) throw Error(ErrorKind::Input, "cannot write output file " + path.string());
    }
    void line(const std::string& text) {
        out_ << text << '\n';
        out_.flush();
        if (!out_) throw Error(ErrorKind::Input, "cannot write output file " + path_.string());
    }

private:
    fs::path path_;
    std::ofstream out_;
};

double percentile(std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    const double pos = q * (v.size() - 1);
    const size_t lo = static_cast<size_t>(std::floor(pos)), hi = static_cast<size_t>(std::ceil(pos));
    return v[lo] + (v[hi] - v[lo]) * (pos - lo);
}

}  // namespace

int main(int argc, char** argv) {
    cv::utils::logging::setLogLevel(cv::utils::logging::LOG_LEVEL_SILENT);
    setenv("OPENCV_FFMPEG_LOGLEVEL", "-8", 0);
    // Debian's OpenCV also has GStreamer, which prints its own errors on a bad file: cameras go to V4L2 instead
    setenv("OPENCV_VIDEOIO_PRIORITY_GSTREAMER", "0", 0);
    setenv("OPENVINO_TELEMETRY_OPTOUT", "1", 1);
    std::signal(SIGINT, [](int) { g_interrupted = true; });

    long frames_done = 0, updates = 0;
    double track_seconds = 0.0;
    std::vector<double> scores, latencies;
    std::vector<double> pre_ms, net_ms, post_ms;
    std::unique_ptr<ettrack::tool::FrameSource> source;
    std::vector<std::string> written;
    int code = 0;
    try {
        const Options o = parse_args(argc, argv);
        const std::optional<ettrack::StatusParams> status = status_over(o);
        source = ettrack::tool::open_input(o.input, o.realtime, o.open_timeout, o.read_timeout);
        std::vector<cv::Rect2d> boxes = initial_boxes(o);
        for (auto& b : boxes) b = ettrack::validate_box(b, source->width(), source->height());
        ettrack::MultiTracker::Params params;
        params.precision = o.precision;
        params.threads = o.threads;
        params.status = status;
        ettrack::MultiTracker tracker(o.onnx, params);
        if (tracker.manifest().weights_note)
            std::cerr << kProg << ": note: " << *tracker.manifest().weights_note << "\n";
        std::unique_ptr<LineWriter> box_out, json_out;
        if (o.output) box_out = std::make_unique<LineWriter>(*o.output), written.push_back(o.output->string());
        if (o.json) json_out = std::make_unique<LineWriter>(*o.json), written.push_back(o.json->string());
        const bool live = source->live();
        ettrack::tool::Frame frame;
        long index = 0;
        while (!g_interrupted && (o.max_frames < 0 || index < o.max_frames) && source->next(frame)) {
            std::vector<cv::Rect2d> out;
            std::vector<double> frame_scores;
            std::vector<std::string> statuses;
            const double t0 = ettrack::tool::now_mono();
            if (index == 0) {
                tracker.init(frame.image, boxes);
                out = boxes;
                statuses.assign(boxes.size(), "tracking");
            } else {
                for (const auto& r : tracker.update(frame.image)) {
                    out.push_back(r.box);
                    frame_scores.push_back(r.score);
                    statuses.emplace_back(ettrack::to_string(r.status));
                }
            }
            const double done = ettrack::tool::now_mono();
            const double seconds = done - t0;
            if (index > 0) {
                ++updates;
                track_seconds += seconds;
                scores.insert(scores.end(), frame_scores.begin(), frame_scores.end());
                if (live) latencies.push_back(done - frame.captured_mono);
                const auto t = tracker.last_timing();
                pre_ms.push_back(t.pre_s * 1e3), net_ms.push_back(t.network_s * 1e3), post_ms.push_back(t.post_s * 1e3);
            }
            if (box_out) {
                std::string line;
                for (const auto& b : out)
                    line += (line.empty() ? "" : ",") + fmt4(b.x) + "," + fmt4(b.y) + "," + fmt4(b.width) + "," +
                            fmt4(b.height);
                box_out->line(line);
            }
            if (json_out) {
                nlohmann::ordered_json rec;
                rec["frame"] = index;
                rec["boxes"] = nlohmann::ordered_json::array();
                for (const auto& b : out)
                    rec["boxes"].push_back({num(b.x, 4), num(b.y, 4), num(b.width, 4), num(b.height, 4)});
                if (index == 0) {
                    rec["scores"] = nullptr;
                } else {
                    rec["scores"] = nlohmann::ordered_json::array();
                    for (double s : frame_scores) rec["scores"].push_back(num(s, 6));
                }
                rec["time_ms"] = num(seconds * 1000.0, 3);
                rec["statuses"] = statuses;
                if (live) {
                    rec["stream_frame"] = frame.index;
                    rec["captured_at"] = num(frame.captured, 6);
                    rec["latency_ms"] = num((done - frame.captured_mono) * 1000.0, 3);
                }
                json_out->line(rec.dump());
            }
            ++frames_done;
            ++index;
        }
        if (o.timing && !pre_ms.empty())
            std::fprintf(stderr, "%s: timing per update, median ms: crops %.2f, network %.2f, decoding %.2f (%zu updates)\n",
                         kProg, percentile(pre_ms, 0.5), percentile(net_ms, 0.5), percentile(post_ms, 0.5),
                         pre_ms.size());
    } catch (const std::exception& e) {  // ettrack::Error, or a failure of OpenVINO or OpenCV: still one line
        std::string msg = e.what();
        msg.erase(std::remove(msg.begin(), msg.end(), '\n'), msg.end());
        if (!written.empty())  // outputs were opened: say what they hold
            msg += "; the results so far (" + std::to_string(frames_done) + " frames) are written";
        std::cerr << kProg << ": error: " << msg << "\n";
        if (source) source->close();
        return 2;
    }
    if (g_interrupted) {
        std::cerr << kProg << ": interrupted; the results so far are written\n";
        code = 130;
    }
    ettrack::tool::StreamStats stats;
    if (source) {
        source->close();
        stats = source->stats();
        if (!source->stopped_early().empty()) {
            std::cerr << kProg << ": warning: " << source->stopped_early() << "; the results so far are written\n";
            code = code ? code : 3;
        }
    }
    double mean = std::nan("");
    if (!scores.empty()) {
        mean = 0.0;
        for (double s : scores) mean += s;
        mean /= static_cast<double>(scores.size());
    }
    const double fps = track_seconds > 0 ? updates / track_seconds : 0.0;
    char line[256];
    std::snprintf(line, sizeof line, "frames %ld, mean FPS %.1f, mean score %.3f", frames_done, fps, mean);
    std::string text = line;
    if (source && source->live()) {
        const double share = stats.read ? static_cast<double>(stats.dropped) / stats.read : 0.0;
        char s[256];
        std::snprintf(s, sizeof s, "; stream frames read %ld, tracked %ld, dropped %ld (%.0f%%)", stats.read,
                      frames_done, stats.dropped, share * 100);
        text += s;
        const long unreached = stats.read - frames_done - stats.dropped;
        if (unreached > 0) text += ", not reached " + std::to_string(unreached);
        if (!latencies.empty()) {
            std::snprintf(s, sizeof s, ", latency median %.0f ms, p90 %.0f ms", percentile(latencies, 0.5) * 1e3,
                          percentile(latencies, 0.9) * 1e3);
            text += s;
        } else {
            text += ", latency n/a";
        }
    }
    if (!written.empty()) {
        text += "; wrote ";
        for (size_t i = 0; i < written.size(); ++i) text += (i ? ", " : "") + written[i];
    }
    std::cout << text << std::endl;
    return code;
}

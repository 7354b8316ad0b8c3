#include "sources.hpp"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <filesystem>
#include <fstream>
#include <mutex>
#include <thread>
#include <vector>

#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <opencv2/videoio.hpp>

#include "ettrack/errors.hpp"

namespace fs = std::filesystem;

namespace ettrack::tool {

double now_mono() {
    return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}
double now_epoch() {
    return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

bool is_stream_url(const std::string& text) {
    std::string lower = text;
    std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
    for (const char* scheme : {"rtsp://", "rtsps://", "http://", "https://", "udp://", "rtmp://", "tcp://"})
        if (lower.rfind(scheme, 0) == 0) return true;
    return false;
}

namespace {

// Bring any decoded frame to BGR uint8 (runtime/sources.py to_bgr); empty stays empty.
cv::Mat to_bgr(const cv::Mat& raw) {
    if (raw.empty()) return raw;
    cv::Mat f = raw;
    if (f.depth() == CV_16U) {  // frame >> 8, as to_bgr (convertTo would round)
        cv::Mat eight(f.size(), CV_MAKETYPE(CV_8U, f.channels()));
        for (int r = 0; r < f.rows; ++r)
            for (int i = 0; i < f.cols * f.channels(); ++i)
                eight.ptr<std::uint8_t>(r)[i] = static_cast<std::uint8_t>(f.ptr<std::uint16_t>(r)[i] >> 8);
        f = eight;
    }
    if (f.channels() == 1) cv::cvtColor(f, f, cv::COLOR_GRAY2BGR);
    else if (f.channels() == 4) cv::cvtColor(f, f, cv::COLOR_BGRA2BGR);
    return f;
}

// Python's natural_key: text parts lower-cased, digit runs compared as numbers, then the name itself.
bool natural_less(const std::string& a, const std::string& b) {
    const auto parts = [](const std::string& s) {
        std::vector<std::pair<bool, std::string>> out;  // (is number, text)
        std::string lower = s;
        std::transform(lower.begin(), lower.end(), lower.begin(), [](unsigned char c) { return std::tolower(c); });
        size_t i = 0;
        std::string text;
        while (i < lower.size()) {
            if (std::isdigit(static_cast<unsigned char>(lower[i]))) {
                out.emplace_back(false, text);
                text.clear();
                size_t j = i;
                while (j < lower.size() && std::isdigit(static_cast<unsigned char>(lower[j]))) ++j;
                std::string digits = lower.substr(i, j - i);
                digits.erase(0, std::min(digits.find_first_not_of('0'), digits.size() - 1));
                out.emplace_back(true, digits);
                i = j;
            } else {
                text += lower[i++];
            }
        }
        out.emplace_back(false, text);
        return out;
    };
    const auto pa = parts(a), pb = parts(b);
    for (size_t i = 0; i < std::min(pa.size(), pb.size()); ++i) {
        const auto& x = pa[i];
        const auto& y = pb[i];
        if (x.first && y.first) {
            if (x.second.size() != y.second.size()) return x.second.size() < y.second.size();
            if (x.second != y.second) return x.second < y.second;
        } else if (x.second != y.second) {
            return x.second < y.second;
        }
    }
    if (pa.size() != pb.size()) return pa.size() < pb.size();
    return a < b;
}

class FirstFrameSource : public FrameSource {
public:
    bool next(Frame& frame) override {
        if (done_) return false;
        cv::Mat img;
        if (!pending_.empty()) {
            img = pending_;
            pending_.release();
        } else {
            img = to_bgr(read());
            if (img.empty()) {
                done_ = true;
                stopped_early_ = end_reason();
                close();
                return false;
            }
        }
        frame.index = frames_read_++;
        frame.image = img;
        frame.captured = now_epoch();
        frame.captured_mono = now_mono();
        return true;
    }

protected:
    void start(const std::string& first_error) {
        pending_ = to_bgr(read());
        if (pending_.empty()) {
            close();
            throw Error(ErrorKind::Input, first_error.empty() ? first_frame_error() : first_error);
        }
        width_ = pending_.cols, height_ = pending_.rows;
    }
    virtual cv::Mat read() = 0;
    virtual std::string first_frame_error() = 0;
    virtual std::string end_reason() { return ""; }

    long frames_read_ = 0;

private:
    cv::Mat pending_;
    bool done_ = false;
};

class ImageFolder : public FirstFrameSource {
public:
    ImageFolder(const fs::path& folder, const std::string& name) : folder_(folder) {
        name_ = name;
        std::error_code ec;
        for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
            const std::string fname = it->path().filename().string();
            std::string ext = it->path().extension().string();
            std::transform(ext.begin(), ext.end(), ext.begin(), [](unsigned char c) { return std::tolower(c); });
            if ((ext == ".jpg" || ext == ".jpeg" || ext == ".png" || ext == ".bmp") && fname[0] != '.' &&
                fs::is_regular_file(it->path()))
                files_.push_back(it->path());
        }
        if (ec) throw Error(ErrorKind::Input, "cannot list folder " + folder.string() + ": " + ec.message());
        if (files_.empty())
            throw Error(ErrorKind::Input, "no images in " + folder.string() + " (looked for bmp, jpeg, jpg, png files)");
        std::sort(files_.begin(), files_.end(), [](const fs::path& a, const fs::path& b) {
            return natural_less(a.filename().string(), b.filename().string());
        });
        start("");
    }

protected:
    cv::Mat read() override {
        if (next_ >= files_.size()) return {};
        cv::Mat img = cv::imread(files_[next_].string(), cv::IMREAD_COLOR);
        if (img.empty()) {
            bad_ = files_[next_].string();
            return {};
        }
        ++next_;
        return img;
    }
    std::string first_frame_error() override { return "cannot decode image " + bad_ + " (corrupt or not an image)"; }
    std::string end_reason() override {
        if (bad_.empty()) return "";
        return "cannot decode image " + bad_ + " (frame " + std::to_string(frames_read_) + " of " +
               std::to_string(files_.size()) + "); stopped after " + std::to_string(frames_read_) + " frames";
    }

private:
    fs::path folder_;
    std::vector<fs::path> files_;
    size_t next_ = 0;
    std::string bad_;
};

class Video : public FirstFrameSource {
public:
    explicit Video(const fs::path& path) : path_(path) {
        name_ = path.stem().string();
        cap_.open(path.string(), cv::CAP_FFMPEG);  // as the Python wheel reads files (no GStreamer)
        if (!cap_.isOpened())
            throw Error(ErrorKind::Input, "empty or unreadable video: " + path.string() + " (OpenCV could not open it)");
        const double count = cap_.get(cv::CAP_PROP_FRAME_COUNT);
        length_ = std::isfinite(count) && count >= 1 ? static_cast<long>(count) : -1;
        start("");
    }
    void close() override { cap_.release(); }

protected:
    cv::Mat read() override {
        cv::Mat f;
        if (!cap_.read(f) || f.empty()) return {};
        return f;
    }
    std::string first_frame_error() override {
        return "empty or unreadable video: " + path_.string() + " (no frame could be decoded)";
    }
    std::string end_reason() override {
        if (length_ > 0 && frames_read_ < length_)
            return "video " + path_.string() + " ended after " + std::to_string(frames_read_) + " of the " +
                   std::to_string(length_) + " frames its header announces (truncated or corrupt file?)";
        return "";
    }

private:
    fs::path path_;
    cv::VideoCapture cap_;
    long length_ = -1;
};

// A camera or stream URL read by its own thread; the tracker takes the newest frame, the others are dropped
// and counted (runtime/live.py). In every-frame mode the reader still runs ahead but nothing is dropped.
class LiveStream : public FrameSource {
public:
    LiveStream(const std::string& spec, bool camera, bool realtime, double open_timeout_s, double read_timeout_s)
        : realtime_(realtime), read_timeout_s_(read_timeout_s) {
        name_ = camera ? "camera" + spec : spec;
        const int open_ms = static_cast<int>(open_timeout_s * 1000), read_ms = static_cast<int>(read_timeout_s * 1000);
        bool opened = false;
        try {
            if (camera) opened = cap_.open(std::stoi(spec));
            else
                opened = cap_.open(spec, cv::CAP_FFMPEG,
                                   {cv::CAP_PROP_OPEN_TIMEOUT_MSEC, open_ms, cv::CAP_PROP_READ_TIMEOUT_MSEC, read_ms});
        } catch (const cv::Exception&) {
            opened = false;
        }
        if (!opened || !cap_.isOpened())
            throw Error(ErrorKind::Input, camera ? "cannot open camera " + spec + " (no such device, or it is busy)"
                                                 : "cannot open stream " + spec + " (unreachable, or not a stream "
                                                   "OpenCV's FFmpeg reads, within " + std::to_string(open_timeout_s) + " s)");
        cv::Mat first;
        if (!cap_.read(first) || first.empty()) {
            cap_.release();
            throw Error(ErrorKind::Input, (camera ? "camera " : "stream ") + spec + " opened but delivered no frame");
        }
        width_ = first.cols, height_ = first.rows;
        first_.index = stats_.read++;  // frame 0, which the box refers to, is tracked first, never dropped
        first_.image = to_bgr(first);
        first_.captured = now_epoch();
        first_.captured_mono = now_mono();
        reader_ = std::thread([this] { run(); });
    }
    ~LiveStream() override { close(); }

    bool live() const override { return true; }
    StreamStats stats() const override {
        std::lock_guard<std::mutex> lock(mu_);
        return stats_;
    }

    bool next(Frame& frame) override {
        if (!first_.image.empty()) {
            frame = first_;
            first_ = Frame();
            return true;
        }
        std::unique_lock<std::mutex> lock(mu_);
        const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(read_timeout_s_);
        while (queue_.empty() && !ended_) {
            if (cv_.wait_until(lock, deadline) == std::cv_status::timeout && queue_.empty()) {
                stopped_early_ = "stream " + name_ + " delivered no frame for " + std::to_string(read_timeout_s_) + " s";
                return false;
            }
        }
        if (queue_.empty()) {
            stopped_early_ = name_ + " stopped delivering frames after " + std::to_string(stats_.read) + " frames";
            return false;
        }
        frame = queue_.front();
        queue_.erase(queue_.begin());
        cv_.notify_all();
        return true;
    }

    void close() override {
        stop_ = true;
        cv_.notify_all();
        if (reader_.joinable()) reader_.join();
        cap_.release();
    }

private:
    void push(const cv::Mat& img) {
        Frame f;
        f.index = stats_.read++;
        f.image = img;
        f.captured = now_epoch();
        f.captured_mono = now_mono();
        if (realtime_ && !queue_.empty()) {
            stats_.dropped += static_cast<long>(queue_.size());  // the newest frame replaces the one not taken
            queue_.clear();
        }
        queue_.push_back(f);
    }

    void run() {
        while (!stop_) {
            cv::Mat f;
            const bool ok = cap_.read(f) && !f.empty();
            std::unique_lock<std::mutex> lock(mu_);
            if (!ok) {
                ended_ = true;
                cv_.notify_all();
                return;
            }
            if (!realtime_)  // every frame: wait for room, never drop
                cv_.wait(lock, [this] { return queue_.size() < 64 || stop_; });
            push(to_bgr(f));
            cv_.notify_all();
        }
    }

    bool realtime_;
    double read_timeout_s_;
    cv::VideoCapture cap_;
    std::thread reader_;
    mutable std::mutex mu_;
    std::condition_variable cv_;
    std::vector<Frame> queue_;
    Frame first_;
    StreamStats stats_;
    std::atomic<bool> stop_{false};
    bool ended_ = false;
};

}  // namespace

std::unique_ptr<FrameSource> open_input(const std::string& spec_in, std::optional<bool> realtime, double open_timeout_s,
                                        double read_timeout_s) {
    std::string text = spec_in;
    text.erase(0, text.find_first_not_of(" \t"));
    text.erase(text.find_last_not_of(" \t") + 1);
    if (text.empty()) throw Error(ErrorKind::Input, "no source given (expected a video file, an image folder or a camera index)");
    std::error_code ec;
    const fs::path path(text);
    const bool exists = fs::exists(path, ec);
    const bool url = is_stream_url(text) && !exists;
    const bool camera = !text.empty() && std::all_of(text.begin(), text.end(), ::isdigit) && !exists;
    const bool rt = realtime.value_or(url || camera);
    if (url || camera) return std::make_unique<LiveStream>(text, camera, rt, open_timeout_s, read_timeout_s);
    if (realtime.value_or(false))
        throw Error(ErrorKind::Input, "--realtime needs a camera or a stream URL in ettrack-track-cpp");
    if (fs::is_directory(path, ec)) {
        const std::string name = fs::absolute(path).lexically_normal().filename().string().empty()
                                     ? fs::absolute(path).lexically_normal().parent_path().filename().string()
                                     : fs::absolute(path).lexically_normal().filename().string();
        if (fs::is_directory(path / "img", ec)) return std::make_unique<ImageFolder>(path / "img", name);
        return std::make_unique<ImageFolder>(path, name);
    }
    if (exists) {
        if (!fs::is_regular_file(path, ec)) throw Error(ErrorKind::Input, "not a video file or folder: " + text);
        if (fs::file_size(path, ec) == 0)
            throw Error(ErrorKind::Input, "empty or unreadable video: " + text + " (the file is empty)");
        std::ifstream probe(path, std::ios::binary);
        if (!probe) throw Error(ErrorKind::Input, "cannot read " + text + ": permission denied");
        return std::make_unique<Video>(path);
    }
    throw Error(ErrorKind::Input, "no such file or folder: " + text);
}

}  // namespace ettrack::tool

// Frame sources of ettrack-track-cpp, as runtime/sources.py and runtime/live.py open them: a video file, an
// image folder (or an OTB sequence folder with img/), a camera index, a stream URL. The first frame is decoded
// at open, so a bad INPUT is an ettrack::Error before anything runs; a source that breaks later ends and says
// why in stopped_early().
#pragma once

#include <memory>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace ettrack::tool {

struct Frame {
    long index = 0;         // the frame's index in its source (a live stream counts the dropped ones)
    cv::Mat image;          // BGR uint8
    double captured = 0.0;  // seconds since the epoch when read
    double captured_mono = 0.0;
};

struct StreamStats {
    long read = 0;
    long dropped = 0;
};

class FrameSource {
public:
    virtual ~FrameSource() = default;
    // The next frame, or false at the end (stopped_early() then says why, if it ended early).
    virtual bool next(Frame& frame) = 0;
    virtual bool live() const { return false; }
    virtual StreamStats stats() const { return {}; }
    virtual void close() {}

    const std::string& name() const { return name_; }
    int width() const { return width_; }
    int height() const { return height_; }
    const std::string& stopped_early() const { return stopped_early_; }

protected:
    std::string name_;
    int width_ = 0, height_ = 0;
    std::string stopped_early_;
};

// INPUT as ettrack-track opens it; realtime unset: newest-frame mode for cameras and URLs, every frame else.
std::unique_ptr<FrameSource> open_input(const std::string& spec, std::optional<bool> realtime, double open_timeout_s,
                                        double read_timeout_s);

bool is_stream_url(const std::string& text);
double now_mono();
double now_epoch();

}  // namespace ettrack::tool

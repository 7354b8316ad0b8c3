// Square crops around a target, exactly as runtime/crop.py takes them (docs/spec.md, "Crop").
#pragma once

#include <array>
#include <cstdint>

#include <opencv2/core.hpp>

namespace ettrack::detail {

// Per-channel mean of a BGR uint8 frame (cv::sum is exact on uint8 in double, as np.mean).
std::array<double, 3> channel_means(const cv::Mat& frame);

// The window of side `side` centred on (cx, cy), padded with `pad` (the means truncated into uint8),
// resized to out_size x out_size with x86 OpenCV's bilinear cv::resize, computed by resize_linear on every CPU
// (skipped when side == out_size); written into `out` (out_size x out_size CV_8UC3, e.g. a view into a batch buffer).
// cv::resize(src, out, out.size()) (INTER_LINEAR) as x86 OpenCV computes it for 8-bit images, bit for bit, on any
// CPU: OpenCV's ARM builds round otherwise (docs/spec.md, "Crop"; runtime/resize.py is the Python twin). `out` is
// allocated by the caller (its size is the target size, its type src's) and written in place.
void resize_linear(const cv::Mat& src, cv::Mat& out);

void crop_patch(const cv::Mat& frame, double cx, double cy, std::int64_t side, int out_size,
                const std::array<double, 3>& pad, cv::Mat& out);

}  // namespace ettrack::detail

#include "crop.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "ettrack/errors.hpp"

namespace ettrack::detail {

namespace {

constexpr float kCoefScale = 2048.0f;  // OpenCV's INTER_RESIZE_COEF_SCALE: 11 fractional bits per weight

struct AxisTable {
    std::vector<int> index;  // first source index of each output index
    std::vector<int> w0, w1;  // its two fixed-point weights
};

// OpenCV's tables along one axis (docs/spec.md, "Crop"). crop.cpp is compiled with -ffp-contract=off: a fused
// multiply-add here (the default on aarch64) would round (d + 0.5) * scale - 0.5 once instead of twice.
AxisTable axis_table(int n_src, int n_dst, bool clamp) {
    AxisTable t;
    t.index.resize(n_dst);
    t.w0.resize(n_dst);
    t.w1.resize(n_dst);
    const double scale = 1.0 / (static_cast<double>(n_dst) / n_src);  // cv::resize inverts dst / src
    for (int d = 0; d < n_dst; ++d) {
        float f = static_cast<float>((d + 0.5) * scale - 0.5);
        int s = static_cast<int>(std::floor(f));
        f -= static_cast<float>(s);
        if (clamp && s < 0) {
            s = 0;
            f = 0.0f;
        }
        if (clamp && s >= n_src - 1) {
            s = n_src - 1;
            f = 0.0f;
        }
        t.index[d] = s;
        t.w0[d] = static_cast<int>(std::nearbyint((1.0f - f) * kCoefScale));  // ties to even, as cvRound
        t.w1[d] = static_cast<int>(std::nearbyint(f * kCoefScale));
    }
    return t;
}

}  // namespace

void resize_linear(const cv::Mat& src, cv::Mat& out) {
    CV_Assert(src.depth() == CV_8U && out.type() == src.type() && !src.empty() && !out.empty());
    const int h = src.rows, w = src.cols, cn = src.channels(), dh = out.rows, dw = out.cols;
    if (w == 2 * dw && h == 2 * dh) {  // OpenCV's area path: the mean of each 2x2 block
        const bool half_up = cn == 1 || cn == 3 || cn == 4;
        for (int y = 0; y < dh; ++y) {
            const std::uint8_t* r0 = src.ptr<std::uint8_t>(2 * y);
            const std::uint8_t* r1 = src.ptr<std::uint8_t>(2 * y + 1);
            std::uint8_t* o = out.ptr<std::uint8_t>(y);
            for (int x = 0; x < dw; ++x)
                for (int k = 0; k < cn; ++k) {
                    const int a = (2 * x) * cn + k, b = a + cn;
                    const int sum = r0[a] + r0[b] + r1[a] + r1[b];
                    o[x * cn + k] = static_cast<std::uint8_t>(
                        half_up ? (sum + 2) >> 2 : static_cast<int>(std::nearbyint(sum * 0.25f)));
                }
        }
        return;
    }
    const AxisTable tx = axis_table(w, dw, true), ty = axis_table(h, dh, false);
    const int row_len = dw * cn;
    // the horizontal pass of source row r, >> 4, cached for the two output rows in a row that share it
    std::vector<int> h0(row_len), h1(row_len);
    int have0 = -1, have1 = -1;
    auto horizontal = [&](int r, std::vector<int>& dst) {
        const std::uint8_t* s = src.ptr<std::uint8_t>(r);
        for (int x = 0; x < dw; ++x) {
            const int s0 = tx.index[x] * cn, s1 = std::min(tx.index[x] + 1, w - 1) * cn;
            for (int k = 0; k < cn; ++k)
                dst[x * cn + k] = (s[s0 + k] * tx.w0[x] + s[s1 + k] * tx.w1[x]) >> 4;
        }
    };
    for (int y = 0; y < dh; ++y) {
        const int r0 = std::clamp(ty.index[y], 0, h - 1), r1 = std::clamp(ty.index[y] + 1, 0, h - 1);
        if (r0 != have0) {
            if (r0 == have1) std::swap(h0, h1), std::swap(have0, have1);
            else horizontal(r0, h0), have0 = r0;
        }
        if (r1 != have1) {
            if (r1 == have0) h1 = h0;
            else horizontal(r1, h1);
            have1 = r1;
        }
        const int b0 = ty.w0[y], b1 = ty.w1[y];
        std::uint8_t* o = out.ptr<std::uint8_t>(y);
        for (int i = 0; i < row_len; ++i)  // OpenCV's fixed-point vertical pass for 8-bit images
            o[i] = static_cast<std::uint8_t>((((b0 * h0[i]) >> 16) + ((b1 * h1[i]) >> 16) + 2) >> 2);
    }
}

std::array<double, 3> channel_means(const cv::Mat& frame) {
    const cv::Scalar sums = cv::sum(frame);
    const double n = static_cast<double>(frame.rows) * frame.cols;
    return {sums[0] / n, sums[1] / n, sums[2] / n};
}

void crop_patch(const cv::Mat& frame, double cx, double cy, std::int64_t side, int out_size,
                const std::array<double, 3>& pad, cv::Mat& out) {
    if (side < 1 || !std::isfinite(cx) || !std::isfinite(cy))
        throw Error(ErrorKind::Input, "crop: the side must be >= 1 and the centre finite");
    const int sz = static_cast<int>(side);
    const double c = (sz + 1) / 2.0;
    const int xmin = static_cast<int>(std::nearbyint(cx - c));  // Python 3 round: halves to even
    const int ymin = static_cast<int>(std::nearbyint(cy - c));
    const int xmax = xmin + sz, ymax = ymin + sz;  // exclusive
    const int x0 = std::max(xmin, 0), x1 = std::min(xmax, frame.cols);
    const int y0 = std::max(ymin, 0), y1 = std::min(ymax, frame.rows);
    // numpy's float -> uint8 cast truncates toward zero (127.9 -> 127)
    const cv::Scalar colour(static_cast<int>(pad[0]), static_cast<int>(pad[1]), static_cast<int>(pad[2]));
    cv::Mat src;
    if (x0 == xmin && y0 == ymin && x1 == xmax && y1 == ymax) {
        src = frame(cv::Rect(x0, y0, sz, sz));
    } else if (x0 >= x1 || y0 >= y1) {
        out.setTo(colour);  // all padding: resizing a constant image changes nothing
        return;
    } else {
        cv::copyMakeBorder(frame(cv::Rect(x0, y0, x1 - x0, y1 - y0)), src, y0 - ymin, ymax - y1, x0 - xmin,
                           xmax - x1, cv::BORDER_CONSTANT, colour);
    }
    if (sz == out_size) {
        src.copyTo(out);
    } else {
        resize_linear(src, out);
    }
}

}  // namespace ettrack::detail

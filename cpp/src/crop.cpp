#include "crop.hpp"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "ettrack/errors.hpp"

namespace ettrack::detail {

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
        cv::resize(src, out, cv::Size(out_size, out_size));
    }
}

}  // namespace ettrack::detail

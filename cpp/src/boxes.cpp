#include "ettrack/boxes.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <regex>
#include <sstream>
#include <vector>

#include "ettrack/errors.hpp"

namespace ettrack {

namespace {

const std::regex kSep(R"(\s*,\s*|\s+)");
const std::regex kNumber(R"([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)");
const std::regex kNan(R"([+-]?nan)", std::regex::icase);

std::string strip(const std::string& s) {
    const auto b = s.find_first_not_of(" \t\r\n\f\v");
    if (b == std::string::npos) return "";
    const auto e = s.find_last_not_of(" \t\r\n\f\v");
    return s.substr(b, e - b + 1);
}

std::vector<std::string> split(const std::string& s) {
    std::vector<std::string> out;
    std::sregex_token_iterator it(s.begin(), s.end(), kSep, -1), end;
    for (; it != end; ++it) out.push_back(*it);
    return out;
}

// runtime/boxes.py parse_numbers: plain decimal numbers, optional () or [] around them.
std::vector<double> parse_numbers(std::string s, bool allow_nan) {
    s = strip(s);
    if (s.size() >= 2 && ((s.front() == '(' && s.back() == ')') || (s.front() == '[' && s.back() == ']')))
        s = strip(s.substr(1, s.size() - 2));
    if (s.empty()) throw std::invalid_argument("no numbers");
    std::vector<double> values;
    for (const auto& tok : split(s)) {
        if (tok.empty()) throw std::invalid_argument("empty value between separators");
        if (allow_nan && std::regex_match(tok, kNan)) {
            values.push_back(std::nan(""));
            continue;
        }
        if (!std::regex_match(tok, kNumber)) throw std::invalid_argument("'" + tok + "' is not a number");
        const double v = std::strtod(tok.c_str(), nullptr);
        if (!std::isfinite(v)) throw std::invalid_argument("'" + tok + "' is out of range");
        values.push_back(v);
    }
    return values;
}

std::string fmt(double v) {
    char buf[64];
    std::snprintf(buf, sizeof buf, "%.10g", v);
    return buf;
}

// pysot's area-preserving box of a VOT polygon (common/geometry.py polygon_to_box).
cv::Rect2d polygon_to_box(const std::vector<double>& p) {
    const double xs[4] = {p[0], p[2], p[4], p[6]}, ys[4] = {p[1], p[3], p[5], p[7]};
    const double cx = (((xs[0] + xs[1]) + xs[2]) + xs[3]) / 4, cy = (((ys[0] + ys[1]) + ys[2]) + ys[3]) / 4;
    double x1 = xs[0], x2 = xs[0], y1 = ys[0], y2 = ys[0];
    for (int i = 1; i < 4; ++i) {
        x1 = std::min(x1, xs[i]), x2 = std::max(x2, xs[i]);
        y1 = std::min(y1, ys[i]), y2 = std::max(y2, ys[i]);
    }
    const auto norm = [](double dx, double dy) { return std::sqrt(dx * dx + dy * dy); };
    const double a1 = norm(p[0] - p[2], p[1] - p[3]) * norm(p[2] - p[4], p[3] - p[5]);
    const double a2 = (x2 - x1) * (y2 - y1);
    const double s = a2 > 0 ? std::sqrt(a1 / a2) : std::nan("");
    const double w = s * (x2 - x1) + 1, h = s * (y2 - y1) + 1;
    return {cx - (w - 1) / 2, cy - (h - 1) / 2, w, h};
}

}  // namespace

cv::Rect2d parse_box(const std::string& text) {
    std::vector<double> v;
    try {
        v = parse_numbers(text, false);
    } catch (const std::invalid_argument& e) {
        throw Error(ErrorKind::Box, "invalid box '" + text + "': " + e.what() + "; expected 4 numbers x,y,w,h");
    }
    if (v.size() != 4)
        throw Error(ErrorKind::Box, "invalid box '" + text + "': got " + std::to_string(v.size()) +
                                        " numbers, expected 4 (x,y,w,h)");
    return {v[0], v[1], v[2], v[3]};
}

cv::Rect2d read_init_file(const std::filesystem::path& path) {
    std::error_code ec;
    if (std::filesystem::is_directory(path, ec))
        throw Error(ErrorKind::Input, "ground-truth path is a folder, not a file: " + path.string());
    std::ifstream in(path);
    if (!in) throw Error(ErrorKind::Input, "ground-truth file not found: " + path.string());
    std::string raw;
    int lineno = 0;
    bool first = true;
    while (std::getline(in, raw)) {
        ++lineno;
        if (first && raw.rfind("\xEF\xBB\xBF", 0) == 0) raw = raw.substr(3);  // utf-8-sig
        first = false;
        std::string line = strip(raw);
        if (line.empty() || line[0] == '#') continue;
        std::string s = line;
        if (s.back() == ',') s = strip(s.substr(0, s.size() - 1));
        std::vector<double> v;
        const std::string where = "invalid box in " + path.string() + ", line " + std::to_string(lineno) + ": '" +
                                  line.substr(0, 80) + "'";
        try {
            v = parse_numbers(s, true);
        } catch (const std::invalid_argument& e) {
            throw Error(ErrorKind::Box, where + ": " + e.what());
        }
        if (v.size() != 4 && v.size() != 8)
            throw Error(ErrorKind::Box, where + " has " + std::to_string(v.size()) +
                                            " numbers; expected 4 (x,y,w,h) or 8 (VOT polygon x1,y1,...,x4,y4)");
        const cv::Rect2d box = v.size() == 4 ? cv::Rect2d(v[0], v[1], v[2], v[3]) : polygon_to_box(v);
        if (!(std::isfinite(box.x) && std::isfinite(box.y) && std::isfinite(box.width) &&
              std::isfinite(box.height)))
            throw Error(ErrorKind::Box, where + ": the first box must be finite numbers");
        return box;
    }
    throw Error(ErrorKind::Box, "ground-truth file " + path.string() + " is empty (no box found)");
}

std::optional<std::filesystem::path> find_ground_truth(const std::filesystem::path& folder) {
    std::error_code ec;
    for (const char* name : {"groundtruth_rect.txt", "groundtruth.txt"}) {
        if (std::filesystem::is_regular_file(folder / name, ec)) return folder / name;
    }
    return std::nullopt;
}

cv::Rect2d validate_box(const cv::Rect2d& box, int frame_w, int frame_h) {
    const double x = box.x, y = box.y, w = box.width, h = box.height;
    const std::string shown = fmt(x) + "," + fmt(y) + "," + fmt(w) + "," + fmt(h);
    if (!(std::isfinite(x) && std::isfinite(y) && std::isfinite(w) && std::isfinite(h)))
        throw Error(ErrorKind::Box, "invalid box " + shown + ": values must be finite numbers");
    if (w <= 0 || h <= 0)
        throw Error(ErrorKind::Box, "invalid box " + shown + ": zero or negative size (w=" + fmt(w) +
                                        ", h=" + fmt(h) + ")");
    if (x >= frame_w || y >= frame_h || x + w <= 0 || y + h <= 0)
        throw Error(ErrorKind::Box, "invalid box " + shown + ": outside the frame " + std::to_string(frame_w) +
                                        "x" + std::to_string(frame_h));
    return box;
}

}  // namespace ettrack

// Initial boxes: parsing "x,y,w,h" text, reading ground-truth files, validation (runtime/boxes.py).
#pragma once

#include <filesystem>
#include <optional>
#include <string>

#include <opencv2/core.hpp>

namespace ettrack {

// "x,y,w,h" (commas, blanks, optional () or []) -> box; ErrorKind::Box quoting the text.
cv::Rect2d parse_box(const std::string& text);

// The first box of a ground-truth file (4 values, or an 8-value VOT polygon as pysot's area-preserving box).
cv::Rect2d read_init_file(const std::filesystem::path& path);

// A sequence folder's groundtruth_rect.txt or groundtruth.txt, if there is one.
std::optional<std::filesystem::path> find_ground_truth(const std::filesystem::path& folder);

// Finite, positive size, overlapping a frame_w x frame_h frame; else ErrorKind::Box.
cv::Rect2d validate_box(const cv::Rect2d& box, int frame_w, int frame_h);

}  // namespace ettrack

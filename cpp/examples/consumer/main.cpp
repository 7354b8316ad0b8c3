// consumer EXPORT_DIR x,y,w,h FRAME...: track one target through image files, one "x,y,w,h score status" line each.
#include <cstdio>
#include <opencv2/imgcodecs.hpp>
#include <ettrack/boxes.hpp>
#include <ettrack/tracker.hpp>

int main(int argc, char** argv) try {
    if (argc < 4) return std::fprintf(stderr, "usage: consumer EXPORT_DIR x,y,w,h FRAME...\n"), 2;
    ettrack::Tracker tracker(argv[1], {"fp32", 2});  // precision, threads
    tracker.init(cv::imread(argv[3]), ettrack::parse_box(argv[2]));
    for (int i = 4; i < argc; ++i) {
        const ettrack::TrackResult r = tracker.update(cv::imread(argv[i]));
        std::printf("%.4f,%.4f,%.4f,%.4f %.6f %s\n", r.box.x, r.box.y, r.box.width, r.box.height, r.score,
                    ettrack::to_string(r.status));
    }
} catch (const ettrack::Error& e) {
    return std::fprintf(stderr, "consumer: %s\n", e.what()), 2;
}

// The two exported graphs on OpenVINO's CPU plugin, configured as runtime/openvino_backend.py configures them:
// fp32 pinned with INFERENCE_PRECISION_HINT f32, bf16 only on CPUs with native bf16, int8 from the QDQ variant,
// LATENCY hint, one stream, no pinning, and one model compiled per input shape (N, S).
#pragma once

#include <filesystem>
#include <map>
#include <memory>
#include <string>
#include <vector>

#include <openvino/openvino.hpp>

#include "ettrack/manifest.hpp"

namespace ettrack::detail {

class Graph {
public:
    Graph(ov::Core& core, std::shared_ptr<ov::Model> model, std::string role, std::filesystem::path path,
          ov::AnyMap config);
    // Runs the model compiled for these input shapes (compiled on first use); outputs copied out as float.
    std::vector<std::vector<float>> run(const std::vector<ov::Tensor>& inputs);
    ov::CompiledModel& compiled(const std::vector<ov::Shape>& shapes);

    std::function<void(const std::vector<ov::Shape>&, ov::CompiledModel&)> check;

private:
    struct Entry {
        ov::CompiledModel model;
        ov::InferRequest request;
    };
    Entry& entry(const std::vector<ov::Shape>& shapes);

    ov::Core& core_;
    std::shared_ptr<ov::Model> model_;
    std::string role_;
    std::filesystem::path path_;
    ov::AnyMap config_;
    std::vector<std::string> input_names_;
    std::map<std::vector<ov::Shape>, Entry> compiled_;
};

class OpenVINOGraphs {
public:
    OpenVINOGraphs(const std::filesystem::path& dir, const std::string& precision, int threads);

    const Manifest& manifest() const { return manifest_; }
    // (N,T,T,3) uint8 crops -> (N,96,8,8) features, flat.
    std::vector<float> template_features(const unsigned char* crops, size_t n);
    // features (N,96,8,8) + (N,S,S,3) uint8 crops -> cls (N,1,s,s), reg (N,4,s,s), flat.
    void search_maps(const float* features, const unsigned char* crops, size_t n, int search_size,
                     std::vector<float>& cls, std::vector<float>& reg);
    ov::Shape feature_shape() const { return feature_shape_; }

private:
    Manifest manifest_;
    std::string precision_;
    std::unique_ptr<ov::Core> core_;
    std::unique_ptr<Graph> template_;
    std::unique_ptr<Graph> search_;
    ov::Shape feature_shape_;  // (96, 8, 8)
};

}  // namespace ettrack::detail

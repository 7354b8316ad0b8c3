#include "openvino_graphs.hpp"

#include <cstdlib>
#include <fstream>
#include <set>
#include <sstream>

#include "ettrack/errors.hpp"

namespace ettrack::detail {

namespace {

// OpenVINO's multi-line exception text reduced to what it says (runtime/openvino_backend.py one_line).
std::string one_line(const std::exception& e) {
    std::istringstream in(e.what());
    std::string line, kept, last;
    while (std::getline(in, line)) {
        const auto b = line.find_first_not_of(" \t");
        if (b == std::string::npos) continue;
        line = line.substr(b);
        last = line;
        if (line.rfind("Exception from src/", 0) == 0 || line.rfind("Check '", 0) == 0 ||
            line.rfind("FrontEnd API failed with", 0) == 0)
            continue;
        kept += (kept.empty() ? "" : " ") + line;
    }
    if (kept.empty()) kept = last;
    return kept.substr(0, 300);
}

std::string dtype_name(const std::string& d) {
    if (d == "tensor(float)" || d == "float" || d == "f32") return "float32";
    if (d == "tensor(uint8)" || d == "u8") return "uint8";
    return d;
}

std::string shape_text(const ov::PartialShape& s) { return s.to_string(); }

// A graph as OpenVINO read it, held to the manifest: names and order, dtypes, every fixed dimension.
void check_io(const std::string& role, const std::filesystem::path& path, const ov::Model& model,
              const GraphSpec& spec) {
    const auto names = [](const std::vector<ov::Output<const ov::Node>>& ports) {
        std::vector<std::string> n;
        for (const auto& p : ports) n.push_back(p.get_any_name());
        return n;
    };
    const auto want = [](const std::vector<TensorSpec>& ts) {
        std::vector<std::string> n;
        for (const auto& t : ts) n.push_back(t.name);
        return n;
    };
    const auto join = [](const std::vector<std::string>& v) {
        std::string s = "[";
        for (size_t i = 0; i < v.size(); ++i) s += (i ? ", '" : "'") + v[i] + "'";
        return s + "]";
    };
    const auto in = names(model.inputs()), out = names(model.outputs());
    if (in != want(spec.inputs) || out != want(spec.outputs))
        throw Error(ErrorKind::ModelFile, role + " graph " + path.string() + " does not match the manifest: inputs " +
                                              join(in) + " vs " + join(want(spec.inputs)) + ", outputs " + join(out) +
                                              " vs " + join(want(spec.outputs)));
    const auto check = [&](const std::vector<ov::Output<const ov::Node>>& ports, const std::vector<TensorSpec>& ts) {
        for (size_t i = 0; i < ports.size(); ++i) {
            const auto& t = ts[i];
            const std::string got = dtype_name(ports[i].get_element_type().get_type_name());
            if (got != dtype_name(t.dtype))
                throw Error(ErrorKind::ModelFile, role + " graph " + path.string() + ": " + t.name + " is " + got +
                                                      ", the manifest says " + t.dtype);
            const ov::PartialShape shape = ports[i].get_partial_shape();
            bool agree = shape.rank().is_static() && shape.rank().get_length() == static_cast<long>(t.shape.size());
            for (size_t d = 0; agree && d < t.shape.size(); ++d) {
                const bool got_fixed = shape[d].is_static();
                if (got_fixed || t.shape[d].value)
                    agree = got_fixed && t.shape[d].value && shape[d].get_length() == *t.shape[d].value;
            }
            if (!agree)
                throw Error(ErrorKind::ModelFile, role + " graph " + path.string() + ": " + t.name + " has shape " +
                                                      shape_text(shape) + ", which the manifest does not declare");
        }
    };
    check(model.inputs(), spec.inputs);
    check(model.outputs(), spec.outputs);
}

std::shared_ptr<ov::Model> read_graph(ov::Core& core, const std::filesystem::path& path, const GraphSpec& spec,
                                      const std::string& role, const std::string& export_id) {
    std::shared_ptr<ov::Model> model;
    try {
        model = core.read_model(path.string());
    } catch (const std::exception& e) {
        throw Error(ErrorKind::ModelFile, "OpenVINO cannot load " + role + " graph " + path.string() + ": " +
                                              one_line(e));
    }
    std::string found = "None";
    if (model->has_rt_info("framework", "ettrack.export_id"))
        found = "'" + model->get_rt_info<std::string>("framework", "ettrack.export_id") + "'";
    if (found != "'" + export_id + "'")
        throw Error(ErrorKind::ModelFile, role + " graph " + path.string() + " belongs to export " + found +
                                              ", the manifest to '" + export_id +
                                              "': template and search graphs must come from the same ettrack-export run");
    check_io(role, path, *model, spec);
    return model;
}

// /proc/cpuinfo, or the file $ETTRACK_CPUINFO names (as ettrack.common.cpu reads it: how the tests run both answers
// of the bf16 refusal on any CPU).
std::string cpuinfo_path() {
    const char* v = std::getenv("ETTRACK_CPUINFO");
    return v && *v ? std::string(v) : std::string("/proc/cpuinfo");
}

std::set<std::string> cpu_flags(bool& readable) {
    std::ifstream in(cpuinfo_path());
    std::set<std::string> flags;
    readable = static_cast<bool>(in);
    std::string line;
    while (std::getline(in, line)) {
        if (line.rfind("flags", 0) == 0 || line.rfind("Features", 0) == 0) {
            std::istringstream words(line.substr(line.find(':') + 1));
            std::string w;
            while (words >> w) flags.insert(w);
            break;
        }
    }
    return flags;
}

std::string cpu_model() {
    std::ifstream in(cpuinfo_path());
    std::string line;
    while (std::getline(in, line))
        if (line.rfind("model name", 0) == 0) {
            const auto b = line.find_first_not_of(" \t", line.find(':') + 1);
            return b == std::string::npos ? "unknown CPU" : line.substr(b);
        }
    return "unknown CPU";
}

// The ISA oneDNN is capped to (ONEDNN_MAX_CPU_ISA, then DNNL_MAX_CPU_ISA), upper case; "" when none.
std::string isa_cap() {
    static const std::set<std::string> known = {
        "SSE41", "AVX", "AVX2", "AVX2_VNNI", "AVX2_VNNI_2", "AVX512_CORE", "AVX512_CORE_VNNI", "AVX512_CORE_BF16",
        "AVX10_1_512", "AVX512_CORE_FP16", "AVX10_1_512_AMX", "AVX512_CORE_AMX", "AVX10_1_512_AMX_FP16",
        "AVX512_CORE_AMX_FP16"};
    for (const char* var : {"ONEDNN_MAX_CPU_ISA", "DNNL_MAX_CPU_ISA"}) {
        const char* v = std::getenv(var);
        if (v && *v) {
            std::string s(v);
            s.erase(0, s.find_first_not_of(" \t"));
            s.erase(s.find_last_not_of(" \t") + 1);
            for (auto& c : s) c = static_cast<char>(std::toupper(static_cast<unsigned char>(c)));
            return known.count(s) ? s : "";
        }
    }
    return "";
}

// Why bf16 must be refused here, or "" (runtime/openvino_backend.py bf16_refusal).
std::string bf16_refusal(ov::Core& core) {
    bool readable = false;
    const auto flags = cpu_flags(readable);
    const bool native = flags.count("amx_bf16") || flags.count("avx512_bf16");
    const std::string model = cpu_model();
    if (readable && !native)
        return "--precision bf16 needs a CPU with native bf16 (AMX-BF16 or AVX512-BF16); this " + model +
               " has neither, and emulated bf16 would be slower and less exact than fp32: use fp32 (or int8)";
    const std::string cap = isa_cap();
    static const std::set<std::string> bf16_isas = {"AVX512_CORE_BF16", "AVX10_1_512", "AVX512_CORE_FP16",
                                                    "AVX10_1_512_AMX", "AVX512_CORE_AMX", "AVX10_1_512_AMX_FP16",
                                                    "AVX512_CORE_AMX_FP16"};
    if (!cap.empty() && !bf16_isas.count(cap))
        return "--precision bf16 needs native bf16, and OpenVINO's oneDNN is capped to " + cap +
               " here (ONEDNN_MAX_CPU_ISA/DNNL_MAX_CPU_ISA), below AVX512_CORE_BF16: use fp32 (or int8), or lift the cap";
    const auto caps = core.get_property("CPU", ov::device::capabilities);
    if (std::find(caps.begin(), caps.end(), "BF16") == caps.end())
        return "--precision bf16: OpenVINO's CPU plugin reports no BF16 capability on this CPU (" + model +
               "): use fp32";
    return "";
}

}  // namespace

Graph::Graph(ov::Core& core, std::shared_ptr<ov::Model> model, std::string role, std::filesystem::path path,
             ov::AnyMap config)
    : core_(core), model_(std::move(model)), role_(std::move(role)), path_(std::move(path)), config_(std::move(config)) {
    for (const auto& p : model_->inputs()) input_names_.push_back(p.get_any_name());
}

Graph::Entry& Graph::entry(const std::vector<ov::Shape>& shapes) {
    auto it = compiled_.find(shapes);
    if (it != compiled_.end()) return it->second;
    std::shared_ptr<ov::Model> model = model_->clone();
    std::map<std::string, ov::PartialShape> reshape;
    for (size_t i = 0; i < shapes.size(); ++i) reshape[input_names_[i]] = ov::PartialShape(shapes[i]);
    ov::CompiledModel compiled;
    try {
        model->reshape(reshape);
        compiled = core_.compile_model(model, "CPU", config_);
    } catch (const std::exception& e) {
        throw Error(ErrorKind::ModelFile, "OpenVINO cannot compile the " + role_ + " graph " + path_.string() + ": " +
                                              one_line(e));
    }
    if (check) check(shapes, compiled);
    ov::InferRequest request = compiled.create_infer_request();
    if (compiled_.size() >= 8) compiled_.erase(compiled_.begin());  // at most two search shapes between inits
    return compiled_.emplace(shapes, Entry{compiled, request}).first->second;
}

ov::CompiledModel& Graph::compiled(const std::vector<ov::Shape>& shapes) { return entry(shapes).model; }

std::vector<std::vector<float>> Graph::run(const std::vector<ov::Tensor>& inputs) {
    std::vector<ov::Shape> shapes;
    for (const auto& t : inputs) shapes.push_back(t.get_shape());
    Entry& e = entry(shapes);
    for (size_t i = 0; i < inputs.size(); ++i) e.request.set_input_tensor(i, inputs[i]);
    e.request.infer();
    std::vector<std::vector<float>> outs;
    for (size_t i = 0; i < e.model.outputs().size(); ++i) {
        const ov::Tensor t = e.request.get_output_tensor(i);
        const float* data = t.data<const float>();
        outs.emplace_back(data, data + t.get_size());
    }
    return outs;
}

OpenVINOGraphs::OpenVINOGraphs(const std::filesystem::path& dir, const std::string& precision, int threads)
    : precision_(precision) {
    std::string variant, hint;
    if (precision == "fp32") variant = "fp32", hint = "f32";
    else if (precision == "bf16") variant = "fp32", hint = "bf16";
    else if (precision == "int8") variant = "int8", hint = "f32";
    else throw Error(ErrorKind::Input, "unknown precision '" + precision + "': choose from fp32, bf16, int8");
    if (threads < 0) throw Error(ErrorKind::Input, "threads must be a whole number >= 1");
    manifest_ = load_manifest(dir, true, variant);
    const auto& [t_spec, s_spec] = manifest_.graphs_for(variant);
    try {
        core_ = std::make_unique<ov::Core>();
    } catch (const std::exception& e) {
        throw Error(ErrorKind::Unavailable, "OpenVINO cannot start its CPU plugin: " + one_line(e));
    }
    if (precision == "bf16") {
        const std::string why = bf16_refusal(*core_);
        if (!why.empty()) throw Error(ErrorKind::Unavailable, why);
    }
    ov::AnyMap config = {ov::hint::inference_precision(ov::element::Type(hint)),
                         ov::hint::performance_mode(ov::hint::PerformanceMode::LATENCY), ov::num_streams(1),
                         ov::hint::enable_cpu_pinning(false)};
    if (threads > 0) config.emplace(ov::inference_num_threads(threads));
    template_ = std::make_unique<Graph>(*core_, read_graph(*core_, dir / t_spec.file, t_spec, "template", manifest_.export_id),
                                        "template", dir / t_spec.file, config);
    search_ = std::make_unique<Graph>(*core_, read_graph(*core_, dir / s_spec.file, s_spec, "search", manifest_.export_id),
                                      "search", dir / s_spec.file, config);
    for (size_t i = 1; i < manifest_.template_graph.outputs[0].shape.size(); ++i)
        feature_shape_.push_back(static_cast<size_t>(*manifest_.template_graph.outputs[0].shape[i].value));
    const std::filesystem::path search_path = dir / s_spec.file;
    const Manifest& m = manifest_;
    // the score map of every search shape compiled is held to the tracker's grid
    search_->check = [search_path, &m](const std::vector<ov::Shape>& shapes, ov::CompiledModel& compiled) {
        const int size = static_cast<int>(shapes[1][1]);
        const ov::Shape out = compiled.outputs()[0].get_shape();
        const int want = m.params.score_size(size);
        if (out.size() != 4 || static_cast<int>(out[2]) != want || static_cast<int>(out[3]) != want)
            throw Error(ErrorKind::ModelFile,
                        "search graph " + search_path.string() + " gives a " + std::to_string(out.size() == 4 ? out[2] : 0) +
                            "x" + std::to_string(out.size() == 4 ? out[3] : 0) + " score map for search size " +
                            std::to_string(size) + ", the manifest's stride " + std::to_string(m.stride) + " a " +
                            std::to_string(want) + "x" + std::to_string(want) +
                            " grid: the manifest's search_sizes or stride do not match the graph");
    };
    // compile the single-target shapes now (a load error shows here, not mid-clip) and check the precision
    const size_t t = static_cast<size_t>(m.template_size), s = static_cast<size_t>(m.params.search_size);
    template_->compiled({ov::Shape{1, t, t, 3}});
    ov::Shape fs{1};
    fs.insert(fs.end(), feature_shape_.begin(), feature_shape_.end());
    ov::CompiledModel& compiled = search_->compiled({fs, ov::Shape{1, s, s, 3}});
    const std::string got = compiled.get_property(ov::hint::inference_precision).get_type_name();
    if (got != hint)
        throw Error(ErrorKind::Unavailable, "OpenVINO compiled the " + precision + " graphs with " + got +
                                                " arithmetic, not " + hint + ": refusing to run them under the " +
                                                precision + " label on this CPU (" + cpu_model() + ")");
}

std::vector<float> OpenVINOGraphs::template_features(const unsigned char* crops, size_t n) {
    const size_t t = static_cast<size_t>(manifest_.template_size);
    ov::Tensor in(ov::element::u8, ov::Shape{n, t, t, 3}, const_cast<unsigned char*>(crops));
    return std::move(template_->run({in})[0]);
}

void OpenVINOGraphs::search_maps(const float* features, const unsigned char* crops, size_t n, int search_size,
                                 std::vector<float>& cls, std::vector<float>& reg) {
    ov::Shape fs{n};
    fs.insert(fs.end(), feature_shape_.begin(), feature_shape_.end());
    const size_t s = static_cast<size_t>(search_size);
    ov::Tensor f(ov::element::f32, fs, const_cast<float*>(features));
    ov::Tensor c(ov::element::u8, ov::Shape{n, s, s, 3}, const_cast<unsigned char*>(crops));
    auto outs = search_->run({f, c});
    cls = std::move(outs[0]);
    reg = std::move(outs[1]);
}

}  // namespace ettrack::detail

// manifest.json read and checked as runtime/manifest.py's load_manifest: nothing taken on trust.
#include "ettrack/manifest.hpp"

#include <algorithm>
#include <climits>
#include <cmath>
#include <fstream>
#include <set>
#include <sstream>

#include <nlohmann/json.hpp>

#include "ettrack/errors.hpp"
#include "status.hpp"
#include "track_math.hpp"

namespace ettrack {

using nlohmann::json;

int TrackerConstants::score_size(int search) const {
    return static_cast<int>(detail::round_half_even(static_cast<double>(search) / stride));
}

const std::pair<GraphSpec, GraphSpec>& Manifest::graphs_for(const std::string& variant) const {
    const auto it = variants.find(variant);
    if (it == variants.end()) {
        std::string names;
        for (const auto& kv : variants) names += (names.empty() ? "" : ", ") + kv.first;
        throw Error(ErrorKind::Unavailable, "this export has no '" + variant + "' graphs (available: " + names +
                                                "); ettrack-export --int8 adds the int8 variant");
    }
    return it->second;
}

StatusParams Manifest::default_status() const {
    if (status_quantity != "score")
        throw Error(ErrorKind::Unavailable,
                    "this export records status thresholds for the quantity '" + status_quantity +
                        "', which only the Python runtime computes (ettrack-track); the C++ runtime reads the score");
    return status.value_or(StatusParams());
}

namespace {

struct Rule {
    bool whole;
    double low;
    std::optional<double> high;
    std::string allowed() const {
        std::ostringstream s;
        s << (whole ? "a whole number" : "a number");
        if (high) s << " in [" << low << ", " << *high << "]";
        else s << " >= " << low;
        return s.str();
    }
    bool holds(const json& v) const {
        if (!v.is_number()) return false;  // JSON true/false or a string is no number
        const double d = v.get<double>();
        if (whole && !v.is_number_integer() && std::floor(d) != d) return false;
        return std::isfinite(d) && d >= low && (!high || d <= *high);
    }
};

// Every key of "tracker" and what it may hold (runtime/manifest.py TRACKER_RULES).
const std::vector<std::pair<std::string, Rule>>& rules() {
    static const std::vector<std::pair<std::string, Rule>> r = {
        {"template_size", {true, 1, std::nullopt}},    {"search_size", {true, 1, std::nullopt}},
        {"small_search_size", {true, 1, std::nullopt}}, {"small_target_ratio", {false, 0, 1.0}},
        {"stride", {true, 1, std::nullopt}},           {"context_amount", {false, 0, std::nullopt}},
        {"penalty_k", {false, 0, std::nullopt}},       {"window_influence", {false, 0, 1.0}},
        {"lr", {false, 0, 1.0}},                       {"min_size", {false, 0, std::nullopt}},
    };
    return r;
}

std::string legacy_name(const std::string& key) {
    if (key == "exemplar_size") return "template_size";
    if (key == "instance_size") return "search_size";
    if (key == "small_instance_size") return "small_search_size";
    return key;
}

[[noreturn]] void fail(const std::string& msg) { throw Error(ErrorKind::ModelFile, msg); }

TrackerConstants tracker_params(const std::string& path, const json& tracker) {
    if (!tracker.is_object()) fail(path + ": tracker must be an object of the tracker's constants");
    std::map<std::string, double> values;
    for (const auto& [key, value] : tracker.items()) {
        const std::string name = legacy_name(key);
        const Rule* rule = nullptr;
        for (const auto& [n, r] : rules())
            if (n == name) rule = &r;
        if (rule == nullptr) {
            std::string allowed;
            for (const auto& kv : rules()) allowed += (allowed.empty() ? "" : ", ") + kv.first;
            fail(path + ": unknown key tracker." + key + " (allowed: " + allowed + ")");
        }
        if (values.count(name)) fail(path + ": tracker." + key + " given twice (as " + key + " and " + name + ")");
        if (!rule->holds(value))
            fail(path + ": tracker." + key + " = " + value.dump() + " is not allowed: " + rule->allowed());
        values[name] = value.get<double>();
    }
    std::string missing;
    for (const auto& kv : rules())
        if (!values.count(kv.first)) missing += (missing.empty() ? "" : ", ") + kv.first;
    if (!missing.empty()) fail(path + ": tracker is missing " + missing);
    TrackerConstants p;
    p.template_size = static_cast<int>(values["template_size"]);
    p.search_size = static_cast<int>(values["search_size"]);
    p.small_search_size = static_cast<int>(values["small_search_size"]);
    p.small_target_ratio = values["small_target_ratio"];
    p.stride = static_cast<int>(values["stride"]);
    p.context_amount = values["context_amount"];
    p.penalty_k = values["penalty_k"];
    p.window_influence = values["window_influence"];
    p.lr = values["lr"];
    p.min_size = values["min_size"];
    return p;
}

// The optional "status" record (common/params.py StatusParams.from_dict): the keys it names replace the defaults,
// an unknown key, a wrong type or a bad combination is refused.
void read_status(const std::string& path, const json& raw, Manifest& m) {
    if (!raw.contains("status") || raw["status"].is_null()) return;
    const json& record = raw["status"];
    const std::string bad = path + ": the export's manifest records invalid status thresholds: ";
    if (!record.is_object()) fail(bad + "status = " + record.dump() + " is not an object");
    static const std::set<std::string> keys = {"lost_below", "track_above", "frames", "quantity"};
    for (const auto& [key, v] : record.items())
        if (!keys.count(key)) fail(bad + "unknown status parameter '" + key + "'");
    StatusParams p;
    std::string quantity = "score";
    for (const auto& [key, v] : record.items()) {
        if (key == "quantity") {
            if (!v.is_string()) fail(bad + "quantity = " + v.dump() + " is not a string");
            quantity = v.get<std::string>();
        } else if (key == "frames") {
            if (!Rule{true, 1, double(INT_MAX)}.holds(v))
                fail(bad + "frames = " + v.dump() + " is not allowed: a whole number >= 1");
            p.frames = static_cast<int>(v.get<double>());
        } else {
            if (!v.is_number()) fail(bad + key + " = " + v.dump() + " is not a number");
            (key == "lost_below" ? p.lost_below : p.track_above) = v.get<double>();
        }
    }
    const auto& known = detail::status_quantities();
    if (std::find(known.begin(), known.end(), quantity) == known.end()) {
        std::string names;
        for (const auto& q : known) names += (names.empty() ? "" : ", ") + q;
        fail(bad + "status quantity '" + quantity + "' is not one of: " + names);
    }
    const std::string problem = detail::status_problem(p, quantity);
    if (!problem.empty()) fail(bad + problem);
    m.status = p;
    m.status_quantity = quantity;
}

int whole(const std::string& path, const std::string& key, const json& v) {
    if (!Rule{true, 1, std::nullopt}.holds(v))
        fail(path + ": " + key + " = " + v.dump() + " is not allowed: a whole number >= 1");
    return v.get<int>();
}

TensorSpec tensor_spec(const json& d) {
    TensorSpec t;
    t.name = d.at("name").get<std::string>();
    t.dtype = d.at("dtype").get<std::string>();
    for (const auto& dim : d.at("shape")) {
        if (dim.is_number_integer()) t.shape.push_back({dim.get<long long>(), ""});
        else if (dim.is_string()) t.shape.push_back({std::nullopt, dim.get<std::string>()});
        else t.shape.push_back({std::nullopt, ""});
    }
    t.layout = d.value("layout", "");
    return t;
}

GraphSpec graph_spec(const json& d) {
    GraphSpec g;
    g.file = d.at("file").get<std::string>();
    g.sha256 = d.at("sha256").get<std::string>();
    for (const auto& t : d.at("inputs")) g.inputs.push_back(tensor_spec(t));
    for (const auto& t : d.at("outputs")) g.outputs.push_back(tensor_spec(t));
    return g;
}

std::string shape_text(const std::vector<TensorSpec::Dim>& shape) {
    std::string s = "[";
    for (size_t i = 0; i < shape.size(); ++i) {
        if (i) s += ", ";
        s += shape[i].value ? std::to_string(*shape[i].value) : "'" + shape[i].symbol + "'";
    }
    return s + "]";
}

bool fixed(const TensorSpec::Dim& d, long long v) { return d.value && *d.value == v; }

// The top-level sizes agree with "tracker" and with the shapes the manifest declares (runtime/manifest.py).
void check_sizes(const std::string& path, const Manifest& m, const json& raw) {
    const TrackerConstants& p = m.params;
    if (m.template_size != p.template_size)
        fail(path + ": template_size = " + std::to_string(m.template_size) + " disagrees with tracker.template_size = " +
             std::to_string(p.template_size));
    if (m.stride != p.stride)
        fail(path + ": stride = " + std::to_string(m.stride) + " disagrees with tracker.stride = " +
             std::to_string(p.stride));
    const std::set<int> got(m.search_sizes.begin(), m.search_sizes.end());
    const std::set<int> want = {p.search_size, p.small_search_size};
    if (got.size() != m.search_sizes.size() || got != want)
        fail(path + ": search_sizes disagrees with tracker.search_size = " + std::to_string(p.search_size) +
             " and tracker.small_search_size = " + std::to_string(p.small_search_size) +
             " (allowed: exactly those two sizes)");
    if (raw.contains("score_sizes") && !raw["score_sizes"].is_null()) {
        json want_sizes = json::object();
        for (int s : m.search_sizes) want_sizes[std::to_string(s)] = p.score_size(s);
        if (raw["score_sizes"] != want_sizes)
            fail(path + ": score_sizes = " + raw["score_sizes"].dump() +
                 " disagrees with the search sizes and stride (allowed: " + want_sizes.dump() + ")");
    }
    for (const auto& [variant, graphs] : m.variants) {
        const std::string where = path + ": graphs" + (variant == "fp32" ? "" : " of variant " + variant);
        const GraphSpec& t = graphs.first;
        const GraphSpec& s = graphs.second;
        if (t.inputs.empty() || t.outputs.empty() || s.inputs.empty())
            fail(where + ": a graph without inputs or outputs");
        const auto& t_in = t.inputs[0].shape;
        const auto& t_out = t.outputs[0].shape;
        if (t_in.size() != 4 || !fixed(t_in[1], m.template_size) || !fixed(t_in[2], m.template_size))
            fail(where + ": the template graph takes " + shape_text(t_in) + ", not the template_size " +
                 std::to_string(m.template_size));
        const int feature_side = (m.template_size - 1) / m.stride + 1;
        if (t_out.size() != 4 || !fixed(t_out[2], feature_side) || !fixed(t_out[3], feature_side))
            fail(where + ": the template graph gives " + shape_text(t_out) + " features, a stride of " +
                 std::to_string(m.stride) + " on " + std::to_string(m.template_size) + " px would give " +
                 std::to_string(feature_side) + "x" + std::to_string(feature_side) + ": stride = " +
                 std::to_string(m.stride) + " does not match the graphs");
        const auto& s_in = s.inputs[0].shape;
        bool same = s_in.size() == t_out.size();
        for (size_t i = 1; same && i < s_in.size(); ++i)
            same = s_in[i].value == t_out[i].value && s_in[i].symbol == t_out[i].symbol;
        if (!same)
            fail(where + ": the search graph takes features " + shape_text(s_in) + ", the template graph gives " +
                 shape_text(t_out));
    }
}

}  // namespace

Manifest load_manifest(const std::filesystem::path& dir, bool verify_files, const std::string& variant) {
    std::error_code ec;
    if (!std::filesystem::is_directory(dir, ec)) fail("ONNX folder not found: " + dir.string());
    const std::filesystem::path file = dir / "manifest.json";
    const std::string path = file.string();
    if (!std::filesystem::is_regular_file(file, ec))
        fail("no manifest.json in " + dir.string() + ": is this an ettrack-export output folder?");
    json raw;
    {
        std::ifstream in(file);
        if (!in) fail("cannot read manifest " + path);
        try {
            raw = json::parse(in);
        } catch (const json::exception& e) {
            fail("corrupt manifest " + path + ": " + e.what());
        }
    }
    if (!raw.is_object()) fail("corrupt manifest " + path + ": not a JSON object");
    if (!raw.contains("format_version") || raw["format_version"] != 1)
        fail(path + ": format_version " + (raw.contains("format_version") ? raw["format_version"].dump() : "None") +
             " is not supported (expected 1)");
    Manifest m;
    try {
        m.params = tracker_params(path, raw.at("tracker"));
        const json& sizes = raw.at("search_sizes");
        if (!sizes.is_array() || sizes.empty())
            fail(path + ": search_sizes = " + sizes.dump() + " is not allowed: a list of whole numbers >= 1");
        m.export_id = raw.at("export_id").get<std::string>();
        m.template_graph = graph_spec(raw.at("graphs").at("template"));
        m.search_graph = graph_spec(raw.at("graphs").at("search"));
        m.color = raw.at("pixels").at("color").get<std::string>();
        m.template_size = whole(path, "template_size", raw.at("template_size"));
        for (const auto& s : sizes) m.search_sizes.push_back(whole(path, "search_sizes[]", s));
        m.stride = whole(path, "stride", raw.at("stride"));
        m.variants["fp32"] = {m.template_graph, m.search_graph};
        if (raw.contains("variants"))
            for (const auto& [name, v] : raw.at("variants").items())
                m.variants[name] = {graph_spec(v.at("template")), graph_spec(v.at("search"))};
        if (raw.contains("checkpoint") && raw["checkpoint"].is_object()) {
            const json& note = raw["checkpoint"].value("note", json());
            if (note.is_string() && !note.get<std::string>().empty()) m.weights_note = note.get<std::string>();
        }
    } catch (const json::exception& e) {
        fail("manifest " + path + " is missing or has a malformed entry: " + e.what());
    }
    read_status(path, raw, m);
    if (m.color != "bgr" && m.color != "rgb") fail(path + ": unknown pixel colour order '" + m.color + "'");
    check_sizes(path, m, raw);
    if (verify_files) {
        const auto& graphs = m.graphs_for(variant);
        for (const auto& [role, spec] : {std::pair<std::string, const GraphSpec*>{"template", &graphs.first},
                                         std::pair<std::string, const GraphSpec*>{"search", &graphs.second}}) {
            const std::filesystem::path f = dir / spec->file;
            if (!std::filesystem::is_regular_file(f, ec)) fail(role + " graph missing: " + f.string());
            if (sha256_file(f) != spec->sha256)
                fail(role + " graph " + f.string() +
                     " does not match the manifest (sha256 differs): the file was changed or comes from another export");
        }
    }
    return m;
}

}  // namespace ettrack

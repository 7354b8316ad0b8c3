// The one exception type of the ettrack C++ library: every problem a caller can fix is an ettrack::Error.
#pragma once

#include <stdexcept>
#include <string>

namespace ettrack {

// What went wrong, as the Python runtime's error classes say it (common/errors.py).
enum class ErrorKind {
    Input,        // an unusable frame, option, file or video (InputError)
    Box,          // a box that cannot start tracking (BoxError)
    ModelFile,    // an export folder that is missing, corrupt or does not match its manifest (ModelFileError)
    Unavailable,  // a precision this export or CPU cannot run, a status quantity only Python computes
};

inline const char* to_string(ErrorKind kind) {
    switch (kind) {
        case ErrorKind::Input: return "input";
        case ErrorKind::Box: return "box";
        case ErrorKind::ModelFile: return "model file";
        case ErrorKind::Unavailable: return "unavailable";
    }
    return "error";
}

// A one-line message meant for the user, and its kind; the tool prints what() and exits 2.
class Error : public std::runtime_error {
public:
    Error(ErrorKind kind, const std::string& message) : std::runtime_error(message), kind_(kind) {}
    ErrorKind kind() const noexcept { return kind_; }

private:
    ErrorKind kind_;
};

}  // namespace ettrack

// Error values for every layer: a code a program can branch on and a message
// a person can act on (what went wrong and where).
#pragma once

#include <expected>
#include <string>
#include <utility>

namespace scanrig {

enum class ErrorCode {
  kInvalidInput,  // malformed file, bad value, nonsense request
  kIo,            // cannot open, read or write
  kConfig,        // configuration rejected
  kNumerical,     // an algorithm could not produce a result
};

struct Error {
  ErrorCode code = ErrorCode::kInvalidInput;
  std::string message;
};

template <class T>
using Result = std::expected<T, Error>;

inline std::unexpected<Error> fail(ErrorCode code, std::string message) {
  return std::unexpected<Error>(Error{code, std::move(message)});
}

}  // namespace scanrig

// Error policy (STYLE.md 5), written once.
//
// * Bad input at a boundary (file, request, CLI flag) throws InputError with a
//   message a user can act on: which file, which field, what was expected.
//   The CLI maps it to exit code 2.
// * Expected algorithmic outcomes (ICP did not converge, target fully
//   occluded) are data in a Result struct, never exceptions.
// * Internal invariants are asserts.
#pragma once

#include <stdexcept>
#include <string>

namespace oanbv {

// Exit codes shared by every CLI subcommand.
enum ExitCode : int { kExitOk = 0, kExitRuntime = 1, kExitBadInput = 2 };

// Invalid input at a boundary. `where` names the file (or request, or flag)
// and `field` the part of it that is wrong; what() is the one-line message
// "where: field 'field': message".
class InputError : public std::runtime_error {
 public:
  InputError(std::string where, std::string field, const std::string& message)
      : std::runtime_error(Format(where, field, message)),
        where_(std::move(where)),
        field_(std::move(field)) {}
  const std::string& where() const { return where_; }
  const std::string& field() const { return field_; }

 private:
  static std::string Format(const std::string& where, const std::string& field,
                            const std::string& message) {
    std::string s = where;
    if (!field.empty()) s += (s.empty() ? "" : ": ") + std::string("field '") + field + "'";
    if (!s.empty()) s += ": ";
    return s + message;
  }
  std::string where_;
  std::string field_;
};

// A failure that is not the user's input (I/O error while writing, GL context
// could not be created, ...). The CLI maps it to exit code 1.
class RuntimeError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

}  // namespace oanbv

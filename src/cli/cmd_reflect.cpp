// `bounce reflect`: reflect a buffer of rays read from files, or a generated one.
#include <iomanip>
#include <iostream>

#include "bounce/error.hpp"
#include "bounce/reflect.hpp"
#include "commands.hpp"

namespace bounce::cli {

Command add_reflect(CLI::App& app) {
    auto* cmd = app.add_subcommand("reflect", "Reflect directions about normals: R = D - 2(D.N)N");
    return {cmd, [] { return 0; }};
}

}  // namespace bounce::cli

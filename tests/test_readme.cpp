// The README's C++ example is tests/readme_example.cpp, compiled and run as its own test; this test
// keeps the copy in the README identical to it.
#include <fstream>
#include <sstream>

#include "support.hpp"

namespace {

std::string read_file(const std::string& path) {
    std::ifstream in(path, std::ios::binary);
    REQUIRE(in);
    std::ostringstream s;
    s << in.rdbuf();
    return s.str();
}

}  // namespace

TEST_CASE("README shows tests/readme_example.cpp verbatim", "[readme]") {
    const std::string readme = read_file(BOUNCE_SOURCE_DIR "/README.md");
    const std::string example = read_file(BOUNCE_SOURCE_DIR "/tests/readme_example.cpp");
    INFO("README.md must contain the text of tests/readme_example.cpp inside a ```cpp block");
    CHECK(readme.find("```cpp\n" + example + "```") != std::string::npos);
}

// bounce_make_sky OUT.exr: writes the procedural environment map of scenes/chrome.json
// (src/bounce/render/sky_map.hpp); `bounce_make_sky scenes/sky.exr` remakes the shipped one.
#include <cstdio>
#include <exception>

#include "bounce/core/error.hpp"
#include "bounce/render/sky_map.hpp"

int main(int argc, char** argv) {
    if (argc != 2) {
        std::fprintf(stderr, "usage: bounce_make_sky OUT.exr\n");
        return 3;
    }
    try {
        bounce::write_procedural_sky(argv[1]);
    } catch (const bounce::Error& e) {
        std::fprintf(stderr, "bounce_make_sky: error: %s\n", e.what());
        return int(e.code());
    }
    return 0;
}

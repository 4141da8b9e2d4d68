// The procedural environment map that scenes/chrome.json looks into (scenes/sky.exr): a sky made by
// bounce itself, so that every scene of scenes/ renders from a clone. `bounce_make_sky OUT.exr`
// (src/tools/make_sky.cpp) writes it; tests/test_render.cpp checks the shipped file against it.
#pragma once

#include <filesystem>
#include <vector>

namespace bounce {

// The map's size in texels: 512 x 256, half floats, about 0.2 MB.
inline constexpr int kSkyMapWidth = 512;
inline constexpr int kSkyMapHeight = 256;

// R, G, B of each texel, rows top to bottom, in the latitude-longitude convention of the renderer
// (docs/SCENES.md, "Background"): a blue gradient down to a pale horizon, a sun disc with a glow in
// the direction the scene's directional light comes from, a few soft clouds, and a ground of soft
// grey and brown checkers below the horizon.
std::vector<float> procedural_sky(int width = kSkyMapWidth, int height = kSkyMapHeight);

// Writes procedural_sky() as the R, G, B channels of a half-float, ZIP-compressed EXR.
void write_procedural_sky(const std::filesystem::path& path);

}  // namespace bounce

// The writers of rendered images (bounce::RenderImage, render/render.hpp): OpenEXR and a PNG
// preview.
#pragma once

#include <filesystem>

#include "bounce/io/exr_io.hpp"

namespace bounce {

struct RenderImage;

// The image as OpenEXR: channels R, G, B, A (A = 1) in half or float, and with `aov` the layers Z
// (depth), N.X/N.Y/N.Z (normal) and bounces, through a temporary file renamed into place.
// Throws Error(Exit::bad_input) for an image without pixels or of the wrong size, or AOVs asked for
// but not rendered; Error(Exit::io) if the file cannot be written.
void write_render_exr(const std::filesystem::path& path, const RenderImage& image, ExrPixel pixel,
                      bool aov);

// An 8-bit sRGB PNG preview: each value times 2^exposure_ev, clamped to [0, 1], sRGB-encoded. The
// same errors as write_render_exr.
void write_render_png(const std::filesystem::path& path, const RenderImage& image,
                      double exposure_ev);

}  // namespace bounce

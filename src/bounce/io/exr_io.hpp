// Ray vectors in OpenEXR images: a layer `D` is the three channels D.X, D.Y, D.Z of one pixel per
// ray, read as float whether stored as half or float, scanline or tiled, single- or multi-part.
#pragma once

#include <array>
#include <cstdint>
#include <filesystem>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/core/limits.hpp"

namespace bounce {

// Default cap on the data window a read accepts: ResourceLimits' image limit, 2^28 pixels (16384 x
// 16384), 3 GiB of float vectors.
inline constexpr std::uint64_t kDefaultMaxExrPixels = ResourceLimits{}.max_pixels;

struct ExrVectors {
    int width = 0;  // of the data window
    int height = 0;
    std::vector<float> xyz;  // 3 floats a pixel, rows top to bottom over the data window
};

// {"D.X", "D.Y", "D.Z"} for layer "D"; {"X", "Y", "Z"} for the unnamed layer "".
std::array<std::string, 3> exr_layer_channels(std::string_view layer);

// Reads a layer from the first part that holds all three of its channels (level 0 of a tiled
// file). Throws Error(Exit::bad_input) naming the file and what is wrong: a missing layer (listing
// the channels the file has), UINT or subsampled channels, deep data, a data window over
// `max_pixels` (checked before anything is allocated), or a damaged file.
ExrVectors read_exr_vectors(const std::filesystem::path& path, std::string_view layer,
                            std::uint64_t max_pixels = kDefaultMaxExrPixels);

// The same for three channels named explicitly, e.g. {"R", "G", "B"}.
ExrVectors read_exr_channels(const std::filesystem::path& path,
                             const std::array<std::string, 3>& channels,
                             std::uint64_t max_pixels = kDefaultMaxExrPixels);

// Both under `limits`: max_pixels, and max_buffer_bytes for the 12 bytes a pixel of the result,
// each checked on the header before anything is allocated.
ExrVectors read_exr_vectors(const std::filesystem::path& path, std::string_view layer,
                            const ResourceLimits& limits);
ExrVectors read_exr_channels(const std::filesystem::path& path,
                             const std::array<std::string, 3>& channels,
                             const ResourceLimits& limits);

enum class ExrPixel { half, float32 };

struct ExrWriteOptions {
    ExrPixel pixel = ExrPixel::float32;  // half rounds each value to the nearest half
    int tile_size = 0;                   // 0: scanline; otherwise square tiles, one level
};

struct ExrLayer {
    std::string name;            // "" for channels X, Y, Z
    std::span<const float> xyz;  // 3 * width * height floats
};

// Writes the layers as channels <name>.X/Y/Z of one ZIP-compressed part whose data window is
// (0, 0)-(width-1, height-1), through a temporary file renamed over `path` once complete.
// Throws Error(Exit::bad_input) for no pixels, no layer, a layer of another size or a layer given
// twice, and Error(Exit::io) if the file cannot be written.
void write_exr_layers(const std::filesystem::path& path, int width, int height,
                      std::span<const ExrLayer> layers, ExrWriteOptions options = {});

void write_exr_vectors(const std::filesystem::path& path, std::string_view layer, int width,
                       int height, std::span<const float> xyz, ExrWriteOptions options = {});

}  // namespace bounce

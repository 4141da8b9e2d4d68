// The OpenEXR writer of vector layers (write_exr_layers): ZIP-compressed scanlines or tiles, in
// half or float, written through an AtomicFile so that a failed write publishes nothing.
#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfIO.h>
#include <OpenEXR/ImfOutputFile.h>
#include <OpenEXR/ImfTileDescription.h>
#include <OpenEXR/ImfTiledOutputFile.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>
#include <stdexcept>

#include "bounce/core/error.hpp"
#include "bounce/io/atomic_file.hpp"
#include "bounce/io/exr_io.hpp"

namespace bounce {

namespace {

namespace fs = std::filesystem;

// An Imf::OStream over the AtomicFile's descriptor. OpenEXR writes the chunk offset table in
// OutputFile's destructor and swallows any exception there, so a write error is also remembered
// here and reported once the file object is gone, rather than publishing a damaged file.
class FdStream : public Imf::OStream {
  public:
    explicit FdStream(const AtomicFile& file)
        : Imf::OStream(file.temp_path().c_str()), fd_(file.fd()) {}

    void write(const char c[], int n) override {
        std::size_t done = 0;
        while (done < std::size_t(n)) {
            const ssize_t k = ::pwrite(fd_, c + done, std::size_t(n) - done, off_t(pos_ + done));
            if (k < 0 && errno == EINTR) continue;
            if (k <= 0) {
                error_ = k < 0 ? errno : ENOSPC;
                throw std::runtime_error(std::strerror(error_));
            }
            done += std::size_t(k);
        }
        pos_ += done;
    }
    uint64_t tellp() override { return pos_; }
    void seekp(uint64_t pos) override { pos_ = pos; }

    int error() const { return error_; }

  private:
    int fd_;
    uint64_t pos_ = 0;
    int error_ = 0;
};

std::array<std::vector<Imath::half>, 3> to_half(std::span<const float> xyz) {
    std::array<std::vector<Imath::half>, 3> planes;
    for (auto& p : planes) p.resize(xyz.size() / 3);
    for (std::size_t i = 0; i < xyz.size() / 3; ++i)
        for (int c = 0; c < 3; ++c) planes[c][i] = Imath::half(xyz[3 * i + c]);
    return planes;
}

void write_part(Imf::OStream& os, const Imf::Header& header, const Imf::FrameBuffer& fb,
                int height) {
    if (header.hasTileDescription()) {
        Imf::TiledOutputFile out(os, header);
        out.setFrameBuffer(fb);
        out.writeTiles(0, out.numXTiles() - 1, 0, out.numYTiles() - 1);
    } else {
        Imf::OutputFile out(os, header);
        out.setFrameBuffer(fb);
        out.writePixels(height);
    }
}

}  // namespace

void write_exr_layers(const fs::path& path, int width, int height, std::span<const ExrLayer> layers,
                      ExrWriteOptions options) {
    if (width <= 0 || height <= 0 || layers.empty())
        bad_input(path.string() + ": write_exr_layers: an image needs pixels and a layer, got " +
                  std::to_string(width) + " x " + std::to_string(height) + " pixels and " +
                  std::to_string(layers.size()) + " layers");
    const std::size_t n = std::size_t(width) * std::size_t(height);
    for (const auto& layer : layers)
        if (layer.xyz.size() != 3 * n)
            bad_input(path.string() + ": write_exr_layers: layer '" + layer.name + "' has " +
                      std::to_string(layer.xyz.size()) + " floats; expected " +
                      std::to_string(3 * n));

    Imf::Header header(width, height);
    header.compression() = Imf::ZIP_COMPRESSION;
    if (options.tile_size > 0)
        header.setTileDescription(Imf::TileDescription(
            unsigned(options.tile_size), unsigned(options.tile_size), Imf::ONE_LEVEL));
    const bool as_half = options.pixel == ExrPixel::half;
    const Imf::PixelType type = as_half ? Imf::HALF : Imf::FLOAT;

    // Half data is converted here (round to nearest) and handed to the library as planes; float
    // data is written straight from the caller's interleaved buffer.
    std::vector<std::array<std::vector<Imath::half>, 3>> halves;
    if (as_half)
        for (const auto& layer : layers) halves.push_back(to_half(layer.xyz));
    Imf::FrameBuffer fb;
    for (std::size_t l = 0; l < layers.size(); ++l) {
        const auto names = exr_layer_channels(layers[l].name);
        for (int c = 0; c < 3; ++c) {
            if (header.channels().findChannel(names[c]))
                bad_input(path.string() + ": write_exr_layers: layer '" + layers[l].name +
                          "' given twice");
            header.channels().insert(names[c], Imf::Channel(type));
            char* base =
                as_half ? reinterpret_cast<char*>(halves[l][c].data())
                        : reinterpret_cast<char*>(const_cast<float*>(layers[l].xyz.data() + c));
            const std::size_t stride = as_half ? sizeof(Imath::half) : 3 * sizeof(float);
            fb.insert(names[c], Imf::Slice(type, base, stride, stride * std::size_t(width)));
        }
    }

    AtomicFile file(path);
    FdStream stream(file);
    try {
        write_part(stream, header, fb, height);
    } catch (const std::exception& e) {
        throw Error(Exit::io, path.string() + ": cannot write OpenEXR file " +
                                  file.temp_path().string() + ": " + e.what());
    }
    if (stream.error())
        throw Error(Exit::io, path.string() + ": cannot write OpenEXR file " +
                                  file.temp_path().string() + " (" + std::strerror(stream.error()) +
                                  ")");
    file.commit();
}

void write_exr_vectors(const fs::path& path, std::string_view layer, int width, int height,
                       std::span<const float> xyz, ExrWriteOptions options) {
    const ExrLayer one{std::string(layer), xyz};
    write_exr_layers(path, width, height, std::span(&one, 1), options);
}

}  // namespace bounce

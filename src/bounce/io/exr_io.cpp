// The OpenEXR reader of vector layers: the header checked through OpenEXRCore before the C++ API
// reads the pixels, band by band. The writer is exr_write.cpp.
#include "bounce/io/exr_io.hpp"

#include <Imath/half.h>
#include <OpenEXR/ImfChannelList.h>
#include <OpenEXR/ImfFrameBuffer.h>
#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfIO.h>
#include <OpenEXR/ImfInputPart.h>
#include <OpenEXR/ImfMultiPartInputFile.h>
#include <OpenEXR/openexr.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <fstream>
#include <stdexcept>

#include "bounce/core/error.hpp"
#include "bounce/io/input_file.hpp"

namespace bounce {

namespace {

namespace fs = std::filesystem;

// Pixels read per readPixels call (rounded to whole chunks: 12 MiB of output). The output grows
// band by band, so a file whose data runs out early fails with little memory touched, however
// large its header says the image is.
constexpr std::uint64_t kBandPixels = std::uint64_t(1) << 20;

// Library messages quote bytes from the damaged header; keep them to one printable line.
std::string printable(std::string_view text, std::size_t max = 300) {
    std::string out;
    for (unsigned char c : text.substr(0, max)) {
        static constexpr char hex[] = "0123456789abcdef";
        if (c >= 0x20 && c < 0x7f)
            out += char(c);
        else
            out += std::string("\\x") + hex[c >> 4] + hex[c & 15];
    }
    return text.size() > max ? out + "..." : out;
}

[[noreturn]] void damaged(const fs::path& path, std::string_view why) {
    bad_input(path.string() + ": damaged or unreadable OpenEXR file: " + printable(why));
}

std::string join(const std::vector<std::string>& names, std::size_t max = 32) {
    std::string s;
    for (std::size_t i = 0; i < names.size() && i < max; ++i)
        s += (i ? ", " : "") + printable(names[i], 64);
    if (names.size() > max) s += ", ... (" + std::to_string(names.size() - max) + " more)";
    return names.empty() ? "no channels" : s;
}

// ---- header checks through OpenEXRCore ---------------------------------------------------------
//
// The C++ API's header parser (OpenEXR 3.1) accepts headers that fuzzers have shown to crash, hang
// or exhaust memory in the library (the damaged/ half of shared/exr-corpus: garbage channel
// lists, a 779-byte file declaring 31 million pixels). OpenEXRCore, the library's newer C layer,
// validates every header field strictly and rejects all 94 of those files while parsing the header
// alone, so every file passes through it before the C++ API sees it.

class CoreHeader {
  public:
    explicit CoreHeader(const fs::path& path) {
        exr_context_initializer_t init = EXR_DEFAULT_CONTEXT_INITIALIZER;
        init.error_handler_fn = &CoreHeader::on_error;
        init.user_data = &first_error_;
        if (exr_start_read(&ctx_, path.c_str(), &init) != EXR_ERR_SUCCESS) {
            ctx_ = nullptr;
            damaged(path, first_error_.empty() ? "the header cannot be parsed" : first_error_);
        }
    }
    ~CoreHeader() {
        if (ctx_) exr_finish(&ctx_);
    }
    CoreHeader(const CoreHeader&) = delete;
    CoreHeader& operator=(const CoreHeader&) = delete;

    exr_const_context_t get() const { return ctx_; }

  private:
    // The first message names the root cause; later ones are its consequences.
    static void on_error(exr_const_context_t ctx, int code, const char* msg) {
        void* user = nullptr;
        if (exr_get_user_data(ctx, &user) != EXR_ERR_SUCCESS || !user) return;
        auto& first = *static_cast<std::string*>(user);
        if (first.empty())
            first = std::string(msg ? msg : "") + " (" + exr_get_error_code_as_string(code) + ")";
    }

    std::string first_error_;
    exr_context_t ctx_ = nullptr;
};

void check(const fs::path& path, exr_result_t rv, const char* what) {
    if (rv != EXR_ERR_SUCCESS)
        damaged(path, std::string(what) + ": " + exr_get_default_error_message(rv));
}

// The C++ API reads every part's chunk offset table (8 bytes a chunk) when it opens a file,
// sized from the header alone. In a real file every entry is in the file, so a header that
// declares more chunks than the file could list is damaged, and refusing it here keeps a
// few-hundred-byte file from making the library allocate gigabytes.
void check_chunk_tables(const fs::path& path, const CoreHeader& core, int parts,
                        std::uint64_t file_bytes) {
    for (int p = 0; p < parts; ++p) {
        int32_t chunks = 0;
        check(path, exr_get_chunk_count(core.get(), p, &chunks), "chunk count");
        if (chunks < 0 || std::uint64_t(chunks) * 8 > file_bytes)
            damaged(path, "part " + std::to_string(p) + " declares " + std::to_string(chunks) +
                              " chunks, whose offset table alone would need " +
                              std::to_string(std::uint64_t(chunks) * 8) + " bytes; the file has " +
                              std::to_string(file_bytes));
    }
}

std::string channel_name(const exr_attr_chlist_entry_t& e) {
    return e.name.str ? std::string(e.name.str, std::size_t(std::max(e.name.length, 0))) : "";
}

// The most a codec can expand its input, doubled for margin: deflate's 1032:1 (a 258-byte match
// in 2 bits) times the codec's own packing. PIZ, DWAA and DWAB get the largest bound of the family
// (RLE then deflate, 64 x 1032), looser than theirs. All-zero 2048 x 2048 images, the most
// compressible there are, reach 931:1 with ZIP, 10.7:1 with B44A and 17000:1 with DWAB.
double max_expansion(exr_compression_t c) {
    const double deflate = 1032;
    switch (c) {
        case EXR_COMPRESSION_NONE:
            return 2 * 1.0;
        case EXR_COMPRESSION_RLE:
            return 2 * 64.0;  // a run of 128 bytes in 2
        case EXR_COMPRESSION_ZIPS:
        case EXR_COMPRESSION_ZIP:
            return 2 * deflate;
        case EXR_COMPRESSION_PXR24:
            return 2 * deflate * 4 / 3;  // 24-bit floats, then deflate
        case EXR_COMPRESSION_B44:
        case EXR_COMPRESSION_B44A:
            return 2 * 32.0 / 3;  // a flat 4x4 block of halves in 3 bytes
        default:
            return 2 * 64 * deflate;
    }
}

std::string compression_name(exr_compression_t c) {
    static const char* names[] = {"NONE",  "RLE", "ZIPS", "ZIP",  "PIZ",
                                  "PXR24", "B44", "B44A", "DWAA", "DWAB"};
    return c >= 0 && c < EXR_COMPRESSION_LAST_TYPE ? names[c] : "unknown";
}

// OpenEXR 3.1's C++ reader trusts the data window: a few hundred bytes claiming 8388608 x 16
// pixels in one ZIP block are "read" without error (it never compares a block's decompressed size
// with the expected one), after allocating and filling 1.5 GiB. No codec can expand the file past
// max_expansion(), so a part whose level-0 pixels need more bytes than that cannot be real.
void check_expansion(const fs::path& path, const CoreHeader& core, int part, std::int64_t w,
                     std::int64_t h, std::uint64_t file_bytes) {
    const exr_attr_chlist_t* list = nullptr;
    check(path, exr_get_channels(core.get(), part, &list), "channel list");
    exr_compression_t comp = EXR_COMPRESSION_NONE;
    check(path, exr_get_compression(core.get(), part, &comp), "compression");
    long double need = 0;  // long double: no overflow for any header
    for (int i = 0; i < list->num_channels; ++i) {
        const auto& e = list->entries[i];
        const int bytes = e.pixel_type == EXR_PIXEL_HALF ? 2 : 4;
        need +=
            (long double)(w / std::max(e.x_sampling, 1)) * (h / std::max(e.y_sampling, 1)) * bytes;
    }
    if (need > (long double)(max_expansion(comp)) * file_bytes)
        damaged(path, "part " + std::to_string(part) + " declares " + std::to_string(w) + " x " +
                          std::to_string(h) + " pixels, " + std::to_string(std::uint64_t(need)) +
                          " bytes of samples, which a " + std::to_string(file_bytes) + "-byte " +
                          compression_name(comp) + " file cannot hold");

    // For a tiled part the C++ reader also allocates one whole tile's samples, and its codec as
    // much again, whatever the data window: tests/fuzz found a 1543-byte file whose tiles
    // declare 1.4 GB (kept as tests/fuzz/regressions/exr_vectors/oom-huge-tiles.exr, a seed of
    // ours with the same 64 x 3801152 tiles). A real tile's
    // samples are in the file too, so the same bound applies to one tile.
    exr_storage_t storage = EXR_STORAGE_SCANLINE;
    check(path, exr_get_storage(core.get(), part, &storage), "storage type");
    if (storage != EXR_STORAGE_TILED) return;
    uint32_t tx = 0, ty = 0;
    exr_tile_level_mode_t level;
    exr_tile_round_mode_t round;
    check(path, exr_get_tile_descriptor(core.get(), part, &tx, &ty, &level, &round),
          "tile description");
    long double tile = 0;
    for (int i = 0; i < list->num_channels; ++i)
        tile += (long double)(tx)*ty * (list->entries[i].pixel_type == EXR_PIXEL_HALF ? 2 : 4);
    if (tile > (long double)(max_expansion(comp)) * file_bytes)
        damaged(path, "part " + std::to_string(part) + " declares tiles of " + std::to_string(tx) +
                          " x " + std::to_string(ty) + " pixels, " +
                          std::to_string(std::uint64_t(tile)) + " bytes of samples each, which a " +
                          std::to_string(file_bytes) + "-byte " + compression_name(comp) +
                          " file cannot hold");
}

const exr_attr_chlist_entry_t* find_channel(const exr_attr_chlist_t* list,
                                            const std::string& name) {
    for (int i = 0; i < list->num_channels; ++i)
        if (channel_name(list->entries[i]) == name) return &list->entries[i];
    return nullptr;
}

// What a read looks for, for its messages: a layer, or three channels named by the caller.
struct Wanted {
    std::array<std::string, 3> names;
    std::string what;  // "layer 'D'", "the unnamed layer", "channels R, G, B"
    bool is_layer;
};

struct ChosenPart {
    int index = -1;
    exr_storage_t storage = EXR_STORAGE_SCANLINE;
    exr_attr_box2i_t window{};
};

// The first part holding all three channels, checked to be readable as float vectors.
ChosenPart choose_part(const fs::path& path, const CoreHeader& core, int parts,
                       const Wanted& wanted) {
    const auto& names = wanted.names;
    std::vector<std::string> present;
    for (int p = 0; p < parts; ++p) {
        const exr_attr_chlist_t* list = nullptr;
        check(path, exr_get_channels(core.get(), p, &list), "channel list");
        const exr_attr_chlist_entry_t* found[3] = {};
        for (int c = 0; c < 3; ++c) found[c] = find_channel(list, names[c]);
        if (!found[0] || !found[1] || !found[2]) {
            for (int i = 0; i < list->num_channels; ++i) {
                std::string n = channel_name(list->entries[i]);
                if (std::find(present.begin(), present.end(), n) == present.end())
                    present.push_back(n);
            }
            continue;
        }
        ChosenPart chosen{p};
        check(path, exr_get_storage(core.get(), p, &chosen.storage), "storage type");
        if (chosen.storage == EXR_STORAGE_DEEP_SCANLINE || chosen.storage == EXR_STORAGE_DEEP_TILED)
            bad_input(path.string() + ": part " + std::to_string(p) + " holds " + wanted.what +
                      " as deep data; expected a flat (scanline or tiled) image");
        for (const auto* e : found) {
            const std::string name = channel_name(*e);
            if (e->pixel_type != EXR_PIXEL_HALF && e->pixel_type != EXR_PIXEL_FLOAT)
                bad_input(path.string() + ": channel '" + name +
                          "' holds UINT samples; expected HALF or FLOAT");
            if (e->x_sampling != 1 || e->y_sampling != 1)
                bad_input(path.string() + ": channel '" + name + "' is subsampled (" +
                          std::to_string(e->x_sampling) + " x " + std::to_string(e->y_sampling) +
                          "); expected one sample a pixel (1 x 1)");
        }
        check(path, exr_get_data_window(core.get(), p, &chosen.window), "data window");
        return chosen;
    }
    if (wanted.is_layer)
        bad_input(path.string() + ": no " + wanted.what + " (channels " + names[0] + ", " +
                  names[1] + ", " + names[2] + " expected; the file has " + join(present) + ")");
    bad_input(path.string() + ": no part has " + wanted.what + " (the file has " + join(present) +
              ")");
}

// Rows per readPixels call: whole chunks (scanline blocks or rows of tiles), so that no chunk is
// decoded twice, and about kBandPixels.
std::size_t band_rows(const fs::path& path, const CoreHeader& core, const ChosenPart& part,
                      std::uint64_t width) {
    std::uint64_t chunk_rows = 1;
    if (part.storage == EXR_STORAGE_TILED) {
        uint32_t tx = 0, ty = 0;
        exr_tile_level_mode_t level;
        exr_tile_round_mode_t round;
        check(path, exr_get_tile_descriptor(core.get(), part.index, &tx, &ty, &level, &round),
              "tile description");
        chunk_rows = ty;
    } else {
        int32_t lines = 1;
        check(path, exr_get_scanlines_per_chunk(core.get(), part.index, &lines),
              "scanlines per chunk");
        chunk_rows = std::uint64_t(std::max(lines, 1));
    }
    chunk_rows = std::max<std::uint64_t>(chunk_rows, 1);
    const std::uint64_t chunks = std::max<std::uint64_t>(1, kBandPixels / (width * chunk_rows));
    return std::size_t(chunks * chunk_rows);
}

// ---- header attributes as the C++ API reads them -----------------------------------------------
//
// OpenEXR 3.1's C++ header parser (Header::readFrom) allocates each attribute value by what the
// file says before reading it: a string attribute's 4-byte length, a string vector's element
// lengths, a preview's width x height. Its walk through the header also differs from
// OpenEXRCore's (most types are read at their fixed length whatever the size field says), so
// Core's strict check does not cover what the C++ parser sees: tests/fuzz found a 12895-byte
// multi-part file that makes it allocate 1.7 GB. (Kept, rebuilt from a seed of ours: an int
// attribute whose size field covers a string attribute with a 1.9 GB length that only the C++
// parser reads, tests/fuzz/regressions/exr_envmap/int-size-hides-string-1.9GB.exr.) So every
// header is walked here the way the C++ parser walks it, and a value that claims more bytes than
// the file has left is refused before that parser runs.

class HeaderWalk {
  public:
    HeaderWalk(const fs::path& path, std::uint64_t file_bytes)
        : path_(path), in_(path, std::ios::binary), size_(file_bytes) {
        if (!in_) damaged(path, "cannot be opened");
    }

    void run() {
        bytes(4);  // magic
        const std::uint64_t version = u32();
        const bool multipart = version & 0x1000;  // MULTI_PART_FILE_FLAG
        for (int part = 0;; ++part) {
            int attributes = 0;
            for (;;) {
                const std::string name = nul_terminated("an attribute name");
                if (name.empty()) break;
                ++attributes;
                const std::string type = nul_terminated("the type of attribute '" + name + "'");
                const std::uint32_t size = u32();
                if (size > 0x7fffffffu) fail(name, "has a negative size");
                value(name, type, size);
            }
            // A multi-part file's headers end with an empty one; a single part has one header.
            if (!multipart || attributes == 0) break;
        }
    }

  private:
    [[noreturn]] void fail(const std::string& name, const std::string& what) {
        damaged(path_, "header attribute '" + printable(name, 64) + "' " + what);
    }

    std::uint64_t left() { return size_ - pos_; }

    void bytes(std::uint64_t n, const std::string& name = "") {
        if (n > left())
            fail(name, "claims " + std::to_string(n) + " bytes at offset " + std::to_string(pos_) +
                           "; the file has " + std::to_string(left()) + " left");
        in_.seekg(std::streamoff(n), std::ios::cur);
        pos_ += n;
    }
    std::uint32_t u32(const std::string& name = "") {
        if (left() < 4) fail(name, "is cut short by the end of the file");
        unsigned char b[4];
        in_.read(reinterpret_cast<char*>(b), 4);
        if (!in_) damaged(path_, "read error in the header");
        pos_ += 4;
        return std::uint32_t(b[0]) | std::uint32_t(b[1]) << 8 | std::uint32_t(b[2]) << 16 |
               std::uint32_t(b[3]) << 24;
    }
    // Xdr::read(is, Name::MAX_LENGTH, s): up to 256 characters, the last of them the NUL.
    std::string nul_terminated(const std::string& what) {
        std::string s;
        for (int i = 0; i < 256; ++i) {
            if (left() == 0) damaged(path_, what + " is cut short by the end of the file");
            const int c = in_.get();
            if (c == std::char_traits<char>::eof()) damaged(path_, "read error in the header");
            ++pos_;
            if (c == 0) return s;
            s += char(c);
        }
        damaged(path_, what + " is longer than 255 characters");
    }

    // What TypedAttribute<T>::readValueFrom reads for each type OpenEXR 3.1 registers; unknown
    // types become OpaqueAttribute, which reads `size` bytes.
    void value(const std::string& name, const std::string& type, std::uint32_t size) {
        static constexpr std::pair<std::string_view, int> fixed[] = {{"box2i", 16},
                                                                     {"box2f", 16},
                                                                     {"chromaticities", 32},
                                                                     {"compression", 1},
                                                                     {"deepImageState", 1},
                                                                     {"double", 8},
                                                                     {"envmap", 1},
                                                                     {"float", 4},
                                                                     {"int", 4},
                                                                     {"keycode", 28},
                                                                     {"lineOrder", 1},
                                                                     {"m33d", 72},
                                                                     {"m33f", 36},
                                                                     {"m44d", 128},
                                                                     {"m44f", 64},
                                                                     {"rational", 8},
                                                                     {"tiledesc", 9},
                                                                     {"timecode", 8},
                                                                     {"v2d", 16},
                                                                     {"v2f", 8},
                                                                     {"v2i", 8},
                                                                     {"v3d", 24},
                                                                     {"v3f", 12},
                                                                     {"v3i", 12}};
        for (const auto& [t, n] : fixed)
            if (type == t) return bytes(std::uint64_t(n), name);
        if (type == "chlist") {  // entries until an empty name; the size field is not used
            while (!nul_terminated("a channel name in '" + name + "'").empty()) bytes(16, name);
        } else if (type == "preview") {
            const std::uint64_t w = u32(name), h = u32(name);
            bytes(4 * w * h, name);  // 2^64 > 4 * (2^32)^2 / 4: no overflow
        } else if (type == "stringvector") {
            const std::uint64_t end = pos_ + size;
            if (size > left()) bytes(size, name);  // fails with the sizes
            while (pos_ < end) {
                const std::uint32_t n = u32(name);
                if (n > 0x7fffffffu) fail(name, "holds a string of negative length");
                bytes(n, name);
            }
        } else if (type == "idmanifest") {
            if (size < 4) fail(name, "is " + std::to_string(size) + " bytes; expected at least 4");
            bytes(size, name);
        } else {  // string, floatvector, and opaque values: `size` bytes
            bytes(size, name);
        }
    }

    const fs::path& path_;
    std::ifstream in_;
    std::uint64_t size_;
    std::uint64_t pos_ = 0;
};

// ---- pixels through the C++ API ----------------------------------------------------------------

void read_pixels(const fs::path& path, const ChosenPart& chosen, std::size_t band,
                 const std::array<std::string, 3>& names, ExrVectors& out) {
    Imf::MultiPartInputFile file(path.c_str());
    Imf::InputPart part(file, chosen.index);
    const Imath::Box2i dw = part.header().dataWindow();
    if (dw.min.x != chosen.window.min.x || dw.min.y != chosen.window.min.y ||
        dw.max.x != chosen.window.max.x || dw.max.y != chosen.window.max.y)
        damaged(path, "the two header parsers disagree on the data window");

    const std::size_t w = std::size_t(out.width), h = std::size_t(out.height);
    out.xyz.reserve(w * h * 3);  // address space only; pages are touched band by band
    out.xyz.resize(std::min(h, band) * w * 3);
    // The frame buffer is addressed by pixel coordinates: pixel (x, y) is at
    // data + 12 * ((x - min.x) + (y - min.y) * w). Slice::Make moves the origin to the data
    // window's corner in integer arithmetic; computing that pointer here would be undefined
    // behaviour for a window far from (0, 0) (y = 10^9 takes it below address 0; UBSan's
    // report on tests/fuzz/regressions/exr_vectors/far-data-window.exr).
    char* data = reinterpret_cast<char*>(out.xyz.data());
    Imf::FrameBuffer fb;
    for (int c = 0; c < 3; ++c)
        fb.insert(names[c], Imf::Slice::Make(Imf::FLOAT, data + 4 * c, dw, 12, 12 * w));
    part.setFrameBuffer(fb);

    for (std::size_t row = 0; row < h; row += band) {
        const std::size_t end = std::min(h, row + band);
        out.xyz.resize(end * w * 3);
        part.readPixels(dw.min.y + int(row), dw.min.y + int(end) - 1);
    }
}

ExrVectors read_vectors(const fs::path& path, const Wanted& wanted, const ResourceLimits& limits) {
    const std::uint64_t max_pixels = limits.max_pixels;
    // Checked on a descriptor of its own; the OpenEXR readers below open the file by name again.
    const InputFile input(path, "an OpenEXR file");
    const std::uint64_t file_bytes = input.size();

    const CoreHeader core(path);
    int parts = 0;
    check(path, exr_get_count(core.get(), &parts), "part count");
    check_chunk_tables(path, core, parts, file_bytes);
    HeaderWalk(path, file_bytes).run();
    const ChosenPart chosen = choose_part(path, core, parts, wanted);

    const auto& win = chosen.window;
    const std::int64_t w = std::int64_t(win.max.x) - win.min.x + 1;
    const std::int64_t h = std::int64_t(win.max.y) - win.min.y + 1;
    if (w <= 0 || h <= 0) damaged(path, "the data window is empty");
    // w and h are below 2^32 each, so their product cannot overflow 64 bits.
    if (std::uint64_t(w) * std::uint64_t(h) > max_pixels)
        bad_input(path.string() + ": data window is " + std::to_string(w) + " x " +
                  std::to_string(h) + " = " + std::to_string(w * h) + " pixels; expected at most " +
                  std::to_string(max_pixels) + " (the pixel limit)" + raise_hint("--max-pixels N"));
    check_buffer(path.string() + ": the " + std::to_string(w) + " x " + std::to_string(h) +
                     " vectors of " + wanted.what,
                 std::uint64_t(w) * std::uint64_t(h) * 3 * sizeof(float), limits);
    check_expansion(path, core, chosen.index, w, h, file_bytes);

    ExrVectors out;
    out.width = int(w);
    out.height = int(h);
    try {
        read_pixels(path, chosen, band_rows(path, core, chosen, std::uint64_t(w)), wanted.names,
                    out);
    } catch (const Error&) {
        throw;
    } catch (const std::bad_alloc&) {
        bad_input(path.string() + ": not enough memory for " + std::to_string(w) + " x " +
                  std::to_string(h) + " pixels of vectors");
    } catch (const std::exception& e) {  // Iex::BaseExc derives from std::exception
        damaged(path, e.what());
    }
    return out;
}

}  // namespace

std::array<std::string, 3> exr_layer_channels(std::string_view layer) {
    const std::string prefix = layer.empty() ? "" : std::string(layer) + ".";
    return {prefix + "X", prefix + "Y", prefix + "Z"};
}

ExrVectors read_exr_vectors(const fs::path& path, std::string_view layer,
                            std::uint64_t max_pixels) {
    return read_exr_vectors(
        path, layer, ResourceLimits{.max_pixels = max_pixels, .max_buffer_bytes = UINT64_MAX});
}

ExrVectors read_exr_vectors(const fs::path& path, std::string_view layer,
                            const ResourceLimits& limits) {
    const std::string what = layer.empty() ? "unnamed layer" : "layer '" + std::string(layer) + "'";
    return read_vectors(path, {exr_layer_channels(layer), what, true}, limits);
}

ExrVectors read_exr_channels(const fs::path& path, const std::array<std::string, 3>& channels,
                             std::uint64_t max_pixels) {
    return read_exr_channels(
        path, channels, ResourceLimits{.max_pixels = max_pixels, .max_buffer_bytes = UINT64_MAX});
}

ExrVectors read_exr_channels(const fs::path& path, const std::array<std::string, 3>& channels,
                             const ResourceLimits& limits) {
    return read_vectors(
        path, {channels, "channels " + join({channels.begin(), channels.end()}), false}, limits);
}

}  // namespace bounce

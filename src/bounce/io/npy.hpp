// NumPy .npy files (format versions 1.0, 2.0 and 3.0, as numpy/lib/format.py defines them), read
// and written through memory maps so that ray buffers larger than memory stream through in chunks.
#pragma once

#include <cstddef>
#include <cstdint>
#include <filesystem>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/io/atomic_file.hpp"
#include "bounce/io/input_file.hpp"

namespace bounce {

// What a .npy header says, before any check of what the caller expects.
struct NpyHeader {
    int major = 1;
    int minor = 0;
    // The dtype: a type string such as '<f4' (without the quotes) or, for a structured dtype, the
    // list literal exactly as the header spells it ("[('x', '<f4'), ('y', '<f4')]").
    std::string descr;
    bool structured = false;  // descr is a list of fields rather than a type string
    bool fortran_order = false;
    std::vector<std::uint64_t> shape;
    std::uint64_t data_offset = 0;  // bytes from the start of the file to the first element
};

// Header bytes cap: NumPy's own reader refuses more than 10000 by default; anything near this is
// not an array header but a damaged or hostile file.
inline constexpr std::size_t kMaxNpyHeaderBytes = std::size_t(1) << 20;

// Parses the header at the start of `file` (the whole file, or at least its header). `name` (the
// file's path) starts every error message. Throws Error(Exit::bad_input).
NpyHeader parse_npy_header(std::span<const std::byte> file, const std::string& name);

// A header's dtype for messages: "'<f8' (float64)", "'>f4' (big-endian float32)".
std::string npy_describe_dtype(const NpyHeader& h);

// "(3, 4)", "(5,)", "()": a shape as Python and NumPy print it.
std::string npy_shape_string(std::span<const std::uint64_t> shape);

// The bytes NumPy would write before the data: magic, version, length and the header dict padded
// with spaces and '\n' so the data starts on a 64-byte boundary. Version 1.0, or 2.0 when the
// header does not fit 1.0's 16-bit length. `descr_literal` is the Python literal ("'<f4'").
std::string make_npy_header(std::string_view descr_literal, bool fortran_order,
                            std::span<const std::uint64_t> shape);

// A .npy file mapped read-only. Opening parses the header; require_f32() then checks the dtype,
// order and shape the caller needs and that the file holds exactly that much data.
class MappedNpy {
  public:
    explicit MappedNpy(const std::filesystem::path& path);
    ~MappedNpy();
    MappedNpy(MappedNpy&& other) noexcept;
    MappedNpy& operator=(MappedNpy&&) = delete;
    MappedNpy(const MappedNpy&) = delete;
    MappedNpy& operator=(const MappedNpy&) = delete;

    const std::filesystem::path& path() const { return path_; }
    const NpyHeader& header() const { return header_; }
    std::uint64_t file_bytes() const { return map_bytes_; }
    // Everything after the header, unchecked against the header's shape.
    std::span<const std::byte> data() const;

    // Requires float32 ('<f4', or '|f4'/'=f4', which mean the same on this little-endian host),
    // C order and shape (n, cols), with the file size exactly header + n * cols * 4 bytes.
    // Throws Error(Exit::bad_input) naming the file, what it holds and what was expected.
    void require_f32(std::size_t cols);

    // Valid after require_f32.
    std::size_t rows() const { return rows_; }
    std::size_t cols() const { return cols_; }
    std::span<const float> floats() const;

    // Drops the resident pages wholly inside rows [first_row, first_row + rows) (madvise
    // MADV_DONTNEED): a streaming reader calls it on rows it is done with so that its resident
    // memory stays bounded. The rows stay readable; they are read from the file again if touched.
    void release(std::size_t first_row, std::size_t rows);

    // Throws Error(Exit::bad_input) if the file is no longer the size, or has been modified since,
    // it was when opened: a reader calls it after its pass, before committing what it wrote.
    void require_unchanged() const { file_.require_unchanged(); }

  private:
    std::filesystem::path path_;
    InputFile file_;
    std::byte* map_ = nullptr;
    std::uint64_t map_bytes_ = 0;
    int mapping_ = -1;  // register_input_mapping's handle
    NpyHeader header_;
    std::size_t rows_ = 0, cols_ = 0, row_bytes_ = 0;
};

// Opens `path` and requires a float32 (n, cols) array; the usual way to read a ray buffer.
MappedNpy open_npy_f32(const std::filesystem::path& path, std::size_t cols);

// A float32 (rows, cols) .npy file being written: created through an AtomicFile, sized and
// reserved up front (a full disk fails here, not halfway), its data region mapped for the caller
// to fill. Nothing appears at `path` until commit().
class NpyWriter {
  public:
    NpyWriter(std::filesystem::path path, std::size_t rows, std::size_t cols);
    // A one-dimensional array of `rows` records of a structured dtype, `descr_literal` as the
    // header spells it ("[('t', '<f4'), ('prim', '<i4')]"), `record_bytes` each; filled through
    // bytes().
    NpyWriter(std::filesystem::path path, std::string_view descr_literal, std::size_t rows,
              std::size_t record_bytes);
    ~NpyWriter();
    NpyWriter(NpyWriter&& other) noexcept;
    NpyWriter& operator=(NpyWriter&&) = delete;
    NpyWriter(const NpyWriter&) = delete;
    NpyWriter& operator=(const NpyWriter&) = delete;

    std::size_t rows() const { return rows_; }
    std::size_t cols() const { return cols_; }
    std::span<float> floats();  // the float32 (rows, cols) form only
    std::span<std::byte> bytes();

    // Writes rows [first_row, first_row + rows) back to the file (msync) and drops the pages wholly
    // inside them from resident memory. Rows may still be written afterwards.
    void release(std::size_t first_row, std::size_t rows);

    // Flushes everything and renames the file into place. Throws Error(Exit::io).
    void commit();

  private:
    void create(const std::string& header, std::optional<std::uint64_t> data_bytes,
                std::span<const std::uint64_t> shape);
    void unmap() noexcept;

    AtomicFile file_;
    std::byte* map_ = nullptr;
    std::uint64_t map_bytes_ = 0;
    std::uint64_t data_offset_ = 0;
    std::size_t rows_ = 0, cols_ = 0, row_bytes_ = 0;
};

// Writes a small float32 (rows, cols) array in one go; data.size() must be rows * cols, else
// Error(Exit::bad_input). Error(Exit::io) if the file cannot be written.
void write_npy_f32(const std::filesystem::path& path, std::span<const float> data, std::size_t rows,
                   std::size_t cols);

}  // namespace bounce

// .npy arrays mapped for reading (MappedNpy) and written in place (NpyWriter); the header is
// npy_header.cpp's.
#include "bounce/io/npy.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <bit>
#include <cerrno>
#include <cstring>
#include <limits>
#include <optional>
#include <stdexcept>

#include "bounce/core/error.hpp"

namespace bounce {

// The data is mapped and used as floats in place, which needs the file's byte order.
static_assert(std::endian::native == std::endian::little,
              "bounce's .npy I/O assumes little-endian");

namespace {

// ---- checked arithmetic -------------------------------------------------------------------------

std::optional<std::uint64_t> checked_mul(std::uint64_t a, std::uint64_t b) {
    std::uint64_t r;
    if (__builtin_mul_overflow(a, b, &r)) return std::nullopt;
    return r;
}

// Bytes of a C-order array of `shape` with items of `item_bytes`, or nullopt past 2^64.
std::optional<std::uint64_t> array_bytes(std::span<const std::uint64_t> shape,
                                         std::uint64_t item_bytes) {
    std::optional<std::uint64_t> total = item_bytes;
    for (auto d : shape)
        if (total) total = checked_mul(*total, d);
    return total;
}

// ---- mapping helpers ----------------------------------------------------------------------------

std::size_t page_size() {
    static const std::size_t size = std::size_t(::sysconf(_SC_PAGESIZE));
    return size;
}

// The whole pages inside [begin, end) of a mapping, as (offset, length); length 0 if none.
std::pair<std::size_t, std::size_t> inner_pages(std::uint64_t begin, std::uint64_t end) {
    const std::size_t page = page_size();
    const std::uint64_t first = (begin + page - 1) / page * page;
    const std::uint64_t last = end / page * page;
    return first < last ? std::pair{std::size_t(first), std::size_t(last - first)}
                        : std::pair{std::size_t(0), std::size_t(0)};
}

void check_row_range(std::size_t first_row, std::size_t rows, std::size_t total) {
    if (first_row > total || rows > total - first_row)
        throw std::out_of_range("npy release: rows " + std::to_string(first_row) + "+" +
                                std::to_string(rows) + " outside an array of " +
                                std::to_string(total) + " rows");
}

}  // namespace

// ---- reader -------------------------------------------------------------------------------------

MappedNpy::MappedNpy(const std::filesystem::path& path) : path_(path), file_(path, "a .npy file") {
    const std::string name = path.string();
    map_bytes_ = file_.size();
    if (map_bytes_ == 0) parse_npy_header({}, name);  // throws: empty file

    // Shared, read-only: pages come straight from the page cache and can be dropped at will. If
    // another process truncates the file while it is mapped, touching the lost pages raises
    // SIGBUS, which the mapping's registration turns into a clear error (register_input_mapping).
    void* p = ::mmap(nullptr, map_bytes_, PROT_READ, MAP_SHARED, file_.fd(), 0);
    if (p == MAP_FAILED) bad_input(name + ": cannot map (" + std::strerror(errno) + ")");
    map_ = static_cast<std::byte*>(p);
    mapping_ = register_input_mapping(map_, map_bytes_, path);
    ::madvise(map_, map_bytes_, MADV_SEQUENTIAL);  // read-ahead for the streaming pass
    try {
        header_ = parse_npy_header({map_, map_bytes_}, name);
    } catch (...) {
        unregister_input_mapping(mapping_);
        ::munmap(map_, map_bytes_);
        throw;
    }
}

MappedNpy::MappedNpy(MappedNpy&& other) noexcept
    : path_(std::move(other.path_)),
      file_(std::move(other.file_)),
      map_(other.map_),
      map_bytes_(other.map_bytes_),
      mapping_(other.mapping_),
      header_(std::move(other.header_)),
      rows_(other.rows_),
      cols_(other.cols_),
      row_bytes_(other.row_bytes_) {
    other.map_ = nullptr;
    other.mapping_ = -1;
}

MappedNpy::~MappedNpy() {
    unregister_input_mapping(mapping_);
    if (map_) ::munmap(map_, map_bytes_);
}

std::span<const std::byte> MappedNpy::data() const {
    return {map_ + header_.data_offset, map_bytes_ - header_.data_offset};
}

void MappedNpy::require_f32(std::size_t cols) {
    const std::string name = path_.string();
    const std::string expected = "'<f4' (float32) of shape (n, " + std::to_string(cols) + ")";
    const auto& h = header_;
    if (h.structured || (h.descr != "<f4" && h.descr != "|f4" && h.descr != "=f4"))
        bad_input(name + ": dtype is " + npy_describe_dtype(h) + "; expected " + expected);
    if (h.fortran_order)
        bad_input(name + ": fortran_order is True; expected False (C order) for " + expected);
    if (h.shape.size() != 2 || h.shape[1] != cols)
        bad_input(name + ": shape is " + npy_shape_string(h.shape) + "; expected " + expected);
    if (h.data_offset % alignof(float) != 0)
        bad_input(name + ": data starts at byte " + std::to_string(h.data_offset) +
                  ", which is not a multiple of 4; expected NumPy's 64-byte aligned header");

    // The size implied by the header must be the size of the file: a truncated file, or one with
    // trailing bytes, is refused rather than read short or padded.
    const std::uint64_t have = map_bytes_ - h.data_offset;
    const auto need = array_bytes(h.shape, sizeof(float));
    const std::string have_text = "the file has " + std::to_string(have) + " bytes after its " +
                                  std::to_string(h.data_offset) + "-byte header";
    if (!need)
        bad_input(name + ": shape " + npy_shape_string(h.shape) +
                  " of float32 needs more than 2^64 bytes of data, but " + have_text);
    if (*need != have)
        bad_input(name + ": shape " + npy_shape_string(h.shape) + " of float32 needs " +
                  std::to_string(*need) + " bytes of data, but " + have_text +
                  (have < *need ? " (truncated)"
                                : " (" + std::to_string(have - *need) + " trailing bytes)"));
    rows_ = std::size_t(h.shape[0]);
    cols_ = cols;
    row_bytes_ = cols * sizeof(float);
}

std::span<const float> MappedNpy::floats() const {
    return {reinterpret_cast<const float*>(map_ + header_.data_offset), rows_ * cols_};
}

void MappedNpy::release(std::size_t first_row, std::size_t rows) {
    check_row_range(first_row, rows, rows_);
    const std::uint64_t begin = header_.data_offset + std::uint64_t(first_row) * row_bytes_;
    const auto [offset, length] = inner_pages(begin, begin + std::uint64_t(rows) * row_bytes_);
    // Advisory: a failure only means the pages stay resident a while longer.
    if (length) ::madvise(map_ + offset, length, MADV_DONTNEED);
}

MappedNpy open_npy_f32(const std::filesystem::path& path, std::size_t cols) {
    MappedNpy npy(path);
    npy.require_f32(cols);
    return npy;
}

// ---- writer -------------------------------------------------------------------------------------

NpyWriter::NpyWriter(std::filesystem::path path, std::size_t rows, std::size_t cols)
    : file_(std::move(path)), rows_(rows), cols_(cols), row_bytes_(cols * sizeof(float)) {
    const std::uint64_t shape[] = {rows, cols};
    create(make_npy_header("'<f4'", false, shape), array_bytes(shape, sizeof(float)), shape);
}

NpyWriter::NpyWriter(std::filesystem::path path, std::string_view descr_literal, std::size_t rows,
                     std::size_t record_bytes)
    : file_(std::move(path)), rows_(rows), cols_(0), row_bytes_(record_bytes) {
    const std::uint64_t shape[] = {rows};
    create(make_npy_header(descr_literal, false, shape), array_bytes(shape, record_bytes), shape);
}

void NpyWriter::create(const std::string& header, std::optional<std::uint64_t> data,
                       std::span<const std::uint64_t> shape) {
    const std::string name = file_.target().string();
    if (!data || *data > std::uint64_t(std::numeric_limits<off_t>::max()) - header.size())
        throw Error(Exit::io, name + ": an array of shape " + npy_shape_string(shape) +
                                  " is too large to write");
    data_offset_ = header.size();
    map_bytes_ = data_offset_ + *data;

    const int fd = file_.fd();
    if (::ftruncate(fd, off_t(map_bytes_)) != 0)
        throw Error(Exit::io, name + ": cannot size " + file_.temp_path().string() + " to " +
                                  std::to_string(map_bytes_) + " bytes (" + std::strerror(errno) +
                                  ")");
    // Reserve the blocks now: a full disk then fails here with ENOSPC instead of as a SIGBUS when
    // the mapping is written. File systems without fallocate only get the sparse size.
    if (const int err = ::posix_fallocate(fd, 0, off_t(map_bytes_)); err != 0 && err != EOPNOTSUPP)
        throw Error(Exit::io, name + ": cannot reserve " + std::to_string(map_bytes_) +
                                  " bytes for it (" + std::strerror(err) + ")");
    void* p = ::mmap(nullptr, map_bytes_, PROT_READ | PROT_WRITE, MAP_SHARED, fd, 0);
    if (p == MAP_FAILED)
        throw Error(Exit::io, name + ": cannot map " + file_.temp_path().string() + " (" +
                                  std::strerror(errno) + ")");
    map_ = static_cast<std::byte*>(p);
    std::memcpy(map_, header.data(), header.size());
}

NpyWriter::NpyWriter(NpyWriter&& other) noexcept
    : file_(std::move(other.file_)),
      map_(other.map_),
      map_bytes_(other.map_bytes_),
      data_offset_(other.data_offset_),
      rows_(other.rows_),
      cols_(other.cols_),
      row_bytes_(other.row_bytes_) {
    other.map_ = nullptr;
}

NpyWriter::~NpyWriter() { unmap(); }

void NpyWriter::unmap() noexcept {
    if (map_) ::munmap(map_, map_bytes_);
    map_ = nullptr;
}

std::span<float> NpyWriter::floats() {
    if (!map_ || cols_ == 0) return {};
    return {reinterpret_cast<float*>(map_ + data_offset_), rows_ * cols_};
}

std::span<std::byte> NpyWriter::bytes() {
    if (!map_) return {};
    return {map_ + data_offset_, std::size_t(map_bytes_ - data_offset_)};
}

void NpyWriter::release(std::size_t first_row, std::size_t rows) {
    check_row_range(first_row, rows, rows_);
    if (!map_) return;
    const std::uint64_t row_bytes = row_bytes_;
    const std::uint64_t begin = data_offset_ + std::uint64_t(first_row) * row_bytes;
    const auto [offset, length] = inner_pages(begin, begin + std::uint64_t(rows) * row_bytes);
    if (!length) return;
    // Writing back synchronously surfaces an I/O error here, at the rows that hit it, and keeps
    // dirty page cache from piling up ahead of the disk; the pages can then be dropped.
    if (::msync(map_ + offset, length, MS_SYNC) != 0)
        throw Error(Exit::io, file_.target().string() + ": cannot write rows " +
                                  std::to_string(first_row) + "..." +
                                  std::to_string(first_row + rows) + " to " +
                                  file_.temp_path().string() + " (" + std::strerror(errno) + ")");
    ::madvise(map_ + offset, length, MADV_DONTNEED);
}

void NpyWriter::commit() {
    if (file_.committed()) return;
    if (map_ && ::msync(map_, map_bytes_, MS_SYNC) != 0)
        throw Error(Exit::io, file_.target().string() + ": cannot write " +
                                  file_.temp_path().string() + " (" + std::strerror(errno) + ")");
    unmap();
    file_.commit();
}

void write_npy_f32(const std::filesystem::path& path, std::span<const float> data, std::size_t rows,
                   std::size_t cols) {
    const auto count = checked_mul(rows, cols);
    if (!count || *count != data.size())
        bad_input(path.string() + ": write_npy_f32: " + std::to_string(data.size()) +
                  " floats given for shape (" + std::to_string(rows) + ", " +
                  std::to_string(cols) + ")");
    const std::uint64_t shape[] = {rows, cols};
    const std::string header = make_npy_header("'<f4'", false, shape);
    AtomicFile file(path);
    file.write(std::as_bytes(std::span(header)));
    file.write(std::as_bytes(data));
    file.commit();
}

}  // namespace bounce

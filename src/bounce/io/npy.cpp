#include "bounce/io/npy.hpp"

#include <fcntl.h>
#include <sys/mman.h>
#include <sys/stat.h>
#include <unistd.h>

#include <bit>
#include <cctype>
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

constexpr std::string_view kMagic = "\x93NUMPY";
constexpr std::size_t kAlign = 64;         // numpy/lib/format.py: ARRAY_ALIGN
constexpr std::size_t kGrowthDigits = 21;  // numpy/lib/format.py: GROWTH_AXIS_MAX_DIGITS
constexpr int kMaxNesting = 32;            // a header is at most a few levels deep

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

// ---- the header dict: a Python literal --------------------------------------------------------

// The subset of Python literal syntax a .npy header uses (NumPy reads it with ast.literal_eval):
// strings, non-negative or negative integers, True/False, tuples, lists and dicts.
struct PyValue {
    enum class Kind { string, integer, boolean, tuple, list, dict } kind;
    std::string str;              // string
    std::uint64_t magnitude = 0;  // integer
    bool negative = false;        // integer
    bool boolean = false;         // boolean
    std::vector<PyValue> items;   // tuple, list; dict: key, value, key, value, ...
    std::string_view source;      // the literal's text in the header, for messages
};

// Printable excerpt of header text for an error message.
std::string excerpt(std::string_view text, std::size_t max = 80) {
    std::string out;
    for (unsigned char c : text.substr(0, max)) {
        if (c >= 0x20 && c < 0x7f) {
            out += char(c);
        } else {
            static constexpr char hex[] = "0123456789abcdef";
            out += c == '\n' ? std::string("\\n") : std::string("\\x") + hex[c >> 4] + hex[c & 15];
        }
    }
    return text.size() > max ? out + "..." : out;
}

class LiteralParser {
  public:
    LiteralParser(std::string_view text, const std::string& name) : text_(text), name_(name) {}

    PyValue parse_document() {
        skip_space();
        PyValue v = value(0);
        skip_space();
        if (pos_ != text_.size()) fail("unexpected text after the header dictionary");
        return v;
    }

  private:
    [[noreturn]] void fail(const std::string& what) const {
        bad_input(name_ + ": cannot parse the .npy header: " + what + " at character " +
                  std::to_string(pos_) + " of \"" + excerpt(text_) + "\"");
    }

    bool more() const { return pos_ < text_.size(); }
    char peek() const { return more() ? text_[pos_] : '\0'; }

    // Python allows any whitespace between tokens inside brackets; NumPy pads with spaces and '\n'.
    void skip_space() {
        while (more() && (peek() == ' ' || peek() == '\t' || peek() == '\n' || peek() == '\r'))
            ++pos_;
    }

    void expect(char c) {
        if (peek() != c) fail(std::string("expected '") + c + "'");
        ++pos_;
    }

    PyValue value(int depth) {
        if (depth > kMaxNesting) fail("literal nested too deeply");
        const std::size_t start = pos_;
        PyValue v;
        const char c = peek();
        if (c == '{') {
            v = dict(depth);
        } else if (c == '(') {
            v = sequence(depth, PyValue::Kind::tuple, ')');
        } else if (c == '[') {
            v = sequence(depth, PyValue::Kind::list, ']');
        } else if (c == '\'' || c == '"') {
            v = string();
        } else if (c == '-' || (c >= '0' && c <= '9')) {
            v = integer();
        } else if (keyword("True")) {
            v.kind = PyValue::Kind::boolean;
            v.boolean = true;
        } else if (keyword("False")) {
            v.kind = PyValue::Kind::boolean;
        } else {
            fail("expected a string, integer, True, False, tuple, list or dict");
        }
        v.source = text_.substr(start, pos_ - start);
        return v;
    }

    bool keyword(std::string_view word) {
        if (text_.substr(pos_, word.size()) != word) return false;
        const std::size_t end = pos_ + word.size();
        if (end < text_.size() && (std::isalnum((unsigned char)text_[end]) || text_[end] == '_'))
            return false;
        pos_ = end;
        return true;
    }

    PyValue dict(int depth) {
        PyValue v;
        v.kind = PyValue::Kind::dict;
        expect('{');
        for (;;) {
            skip_space();
            if (peek() == '}') break;
            PyValue key = value(depth + 1);
            if (key.kind != PyValue::Kind::string) fail("dictionary keys must be strings");
            skip_space();
            expect(':');
            skip_space();
            v.items.push_back(std::move(key));
            v.items.push_back(value(depth + 1));
            skip_space();
            if (peek() == ',') {
                ++pos_;
                continue;
            }
            if (peek() != '}') fail("expected ',' or '}'");
        }
        ++pos_;
        return v;
    }

    // Tuples and lists. As in Python, "(5)" is just 5: a 1-tuple needs its trailing comma.
    PyValue sequence(int depth, PyValue::Kind kind, char close) {
        PyValue v;
        v.kind = kind;
        ++pos_;
        bool comma = false;
        for (;;) {
            skip_space();
            if (peek() == close) break;
            v.items.push_back(value(depth + 1));
            skip_space();
            if (peek() == ',') {
                ++pos_;
                comma = true;
                continue;
            }
            if (peek() != close) fail(std::string("expected ',' or '") + close + "'");
        }
        ++pos_;
        if (kind == PyValue::Kind::tuple && v.items.size() == 1 && !comma) {
            PyValue inner = std::move(v.items.front());
            return inner;
        }
        return v;
    }

    PyValue string() {
        PyValue v;
        v.kind = PyValue::Kind::string;
        const char quote = text_[pos_++];
        for (;;) {
            if (!more() || peek() == '\n') fail("unterminated string");
            char c = text_[pos_++];
            if (c == quote) break;
            if (c == '\\') {
                if (!more()) fail("unterminated string");
                switch (c = text_[pos_++]) {
                    case '\\':
                    case '\'':
                    case '"':
                        break;
                    case 'n':
                        c = '\n';
                        break;
                    case 't':
                        c = '\t';
                        break;
                    case 'r':
                        c = '\r';
                        break;
                    default:
                        --pos_;
                        fail(std::string("unsupported escape '\\") + c + "' in a string");
                }
            }
            v.str += c;
        }
        return v;
    }

    // Plain decimal, as repr() writes it: no leading zeros, no 'L' suffix, no '_' or base prefix.
    PyValue integer() {
        PyValue v;
        v.kind = PyValue::Kind::integer;
        if (peek() == '-') {
            v.negative = true;
            ++pos_;
        }
        const std::size_t first = pos_;
        while (more() && peek() >= '0' && peek() <= '9') {
            auto next = checked_mul(v.magnitude, 10);
            if (!next || *next > std::numeric_limits<std::uint64_t>::max() - (peek() - '0'))
                fail("integer does not fit in 64 bits");
            v.magnitude = *next + std::uint64_t(peek() - '0');
            ++pos_;
        }
        if (pos_ == first) fail("expected digits");
        if (text_[first] == '0' && pos_ - first > 1) fail("integer with a leading zero");
        if (more() && (std::isalnum((unsigned char)peek()) || peek() == '_' || peek() == '.'))
            fail("expected a plain decimal integer");
        return v;
    }

    std::string_view text_;
    const std::string& name_;
    std::size_t pos_ = 0;
};

// ---- the header's three fields ------------------------------------------------------------------

void read_fields(const PyValue& dict, const std::string& name, NpyHeader& h) {
    if (dict.kind != PyValue::Kind::dict)
        bad_input(name + ": the .npy header is " + excerpt(dict.source) +
                  "; expected a dictionary");
    const PyValue *descr = nullptr, *order = nullptr, *shape = nullptr;
    for (std::size_t i = 0; i < dict.items.size(); i += 2) {
        const std::string& key = dict.items[i].str;
        const PyValue** slot = key == "descr"           ? &descr
                               : key == "fortran_order" ? &order
                               : key == "shape"         ? &shape
                                                        : nullptr;
        if (!slot)
            bad_input(name + ": the .npy header has an unexpected key '" + excerpt(key) +
                      "'; expected exactly 'descr', 'fortran_order' and 'shape'");
        if (*slot) bad_input(name + ": the .npy header has the key '" + key + "' twice");
        *slot = &dict.items[i + 1];
    }
    for (auto [field, key] :
         {std::pair{descr, "descr"}, {order, "fortran_order"}, {shape, "shape"}})
        if (!field)
            bad_input(name + ": the .npy header has no '" + key +
                      "' key; expected 'descr', 'fortran_order' and 'shape'");

    if (descr->kind == PyValue::Kind::string) {
        h.descr = descr->str;
    } else if (descr->kind == PyValue::Kind::list) {
        h.descr = std::string(descr->source);
        h.structured = true;
    } else {
        bad_input(name + ": descr is " + excerpt(descr->source) +
                  "; expected a dtype string such as '<f4' or a list of fields");
    }

    if (order->kind != PyValue::Kind::boolean)
        bad_input(name + ": fortran_order is " + excerpt(order->source) +
                  "; expected True or False");
    h.fortran_order = order->boolean;

    bool ok = shape->kind == PyValue::Kind::tuple;
    for (const auto& d : shape->items) ok = ok && d.kind == PyValue::Kind::integer && !d.negative;
    if (!ok)
        bad_input(name + ": shape is " + excerpt(shape->source) +
                  "; expected a tuple of non-negative integers");
    for (const auto& d : shape->items) h.shape.push_back(d.magnitude);
}

std::uint64_t read_le(const std::byte* p, std::size_t bytes) {
    std::uint64_t v = 0;
    for (std::size_t i = 0; i < bytes; ++i) v |= std::uint64_t(p[i]) << (8 * i);
    return v;
}

// ---- dtype names for messages ------------------------------------------------------------------

// "float64", "big-endian float32", or "" for a descr this does not recognise.
std::string dtype_name(std::string_view descr) {
    char order = '|';
    if (!descr.empty() && std::string_view("<>|=").find(descr[0]) != std::string_view::npos) {
        order = descr[0];
        descr.remove_prefix(1);
    }
    if (descr.size() < 2) return "";
    const char kind = descr[0];
    const std::string_view size = descr.substr(1);
    std::string base;
    if (kind == 'f' && (size == "2" || size == "4" || size == "8" || size == "16"))
        base = "float" + std::to_string(8 * std::stoi(std::string(size)));
    else if ((kind == 'i' || kind == 'u') &&
             (size == "1" || size == "2" || size == "4" || size == "8"))
        base = std::string(kind == 'u' ? "uint" : "int") + std::to_string(8 * (size[0] - '0'));
    else if (kind == 'c' && (size == "8" || size == "16"))
        base = "complex" + std::to_string(8 * std::stoi(std::string(size)));
    else if (kind == 'b' && size == "1")
        base = "bool";
    else
        return "";
    return order == '>' && size != "1" ? "big-endian " + base : base;
}

std::string describe_dtype(const NpyHeader& h) {
    if (h.structured) return excerpt(h.descr) + " (a structured dtype)";
    const std::string name = dtype_name(h.descr);
    return "'" + excerpt(h.descr) + "'" + (name.empty() ? "" : " (" + name + ")");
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

struct FdGuard {
    int fd;
    ~FdGuard() {
        if (fd >= 0) ::close(fd);
    }
};

}  // namespace

// ---- header -------------------------------------------------------------------------------------

std::string npy_shape_string(std::span<const std::uint64_t> shape) {
    std::string s = "(";
    for (std::size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
    return s + (shape.size() == 1 ? ",)" : ")");
}

NpyHeader parse_npy_header(std::span<const std::byte> file, const std::string& name) {
    if (file.empty()) bad_input(name + ": file is empty; expected a .npy file");
    const auto text = [&](std::size_t at, std::size_t n) {
        return std::string_view(reinterpret_cast<const char*>(file.data()) + at, n);
    };
    if (file.size() < kMagic.size() || text(0, kMagic.size()) != kMagic)
        bad_input(name + ": not a .npy file: it does not start with \"\\x93NUMPY\"");
    if (file.size() < 10)
        bad_input(name + ": file is " + std::to_string(file.size()) +
                  " bytes, too short for a .npy header");

    NpyHeader h;
    h.major = int(file[6]);
    h.minor = int(file[7]);
    if (h.major < 1 || h.major > 3 || h.minor != 0)
        bad_input(name + ": .npy format version " + std::to_string(h.major) + "." +
                  std::to_string(h.minor) + " is not supported; expected 1.0, 2.0 or 3.0");
    const std::size_t len_bytes = h.major == 1 ? 2 : 4;
    const std::size_t prefix = 8 + len_bytes;
    if (file.size() < prefix)
        bad_input(name + ": file is " + std::to_string(file.size()) +
                  " bytes, too short for a version " + std::to_string(h.major) + ".0 .npy header");
    const std::uint64_t header_len = read_le(file.data() + 8, len_bytes);
    if (header_len > kMaxNpyHeaderBytes)
        bad_input(name + ": .npy header length field says " + std::to_string(header_len) +
                  " bytes; expected at most 1 MiB (the file is damaged or not a NumPy array)");
    if (header_len > file.size() - prefix)
        bad_input(name + ": .npy header length field says " + std::to_string(header_len) +
                  " bytes, but only " + std::to_string(file.size() - prefix) +
                  " bytes follow it in the file");
    h.data_offset = prefix + header_len;

    const PyValue dict = LiteralParser(text(prefix, header_len), name).parse_document();
    read_fields(dict, name, h);
    return h;
}

std::string make_npy_header(std::string_view descr_literal, bool fortran_order,
                            std::span<const std::uint64_t> shape) {
    std::string dict = "{'descr': " + std::string(descr_literal) +
                       ", 'fortran_order': " + (fortran_order ? "True" : "False") +
                       ", 'shape': " + npy_shape_string(shape) + ", }";
    // NumPy (>= 1.24) leaves room to rewrite the growing axis in place; matching it makes our
    // headers byte-identical to np.save's.
    if (!shape.empty())
        dict.append(
            kGrowthDigits - std::to_string(shape[fortran_order ? shape.size() - 1 : 0]).size(),
            ' ');
    for (const std::size_t len_bytes : {2, 4}) {
        const std::size_t hlen = dict.size() + 1;  // + the final '\n'
        const std::size_t pad = kAlign - (kMagic.size() + 2 + len_bytes + hlen) % kAlign;
        const std::size_t field = hlen + pad;
        if (len_bytes == 2 && field > 0xffff) continue;  // too long for 1.0: use 2.0
        std::string out(kMagic);
        out += char(len_bytes == 2 ? 1 : 2);
        out += char(0);
        for (std::size_t i = 0; i < len_bytes; ++i) out += char((field >> (8 * i)) & 0xff);
        out += dict;
        out.append(pad, ' ');
        out += '\n';
        return out;
    }
    throw std::length_error("npy header too long");
}

// ---- reader -------------------------------------------------------------------------------------

MappedNpy::MappedNpy(const std::filesystem::path& path) : path_(path) {
    const std::string name = path.string();
    FdGuard fd{::open(path.c_str(), O_RDONLY | O_CLOEXEC)};
    if (fd.fd < 0) bad_input(name + ": cannot open (" + std::strerror(errno) + ")");
    struct stat st {};
    if (::fstat(fd.fd, &st) != 0) bad_input(name + ": cannot stat (" + std::strerror(errno) + ")");
    if (!S_ISREG(st.st_mode)) bad_input(name + ": not a regular file; expected a .npy file");
    map_bytes_ = std::uint64_t(st.st_size);
    if (map_bytes_ == 0) parse_npy_header({}, name);  // throws: empty file

    // Shared, read-only: pages come straight from the page cache and can be dropped at will. If
    // another process truncates the file while it is mapped, touching the lost pages raises
    // SIGBUS; like any mmap reader, this trusts inputs not to shrink underneath it.
    void* p = ::mmap(nullptr, map_bytes_, PROT_READ, MAP_SHARED, fd.fd, 0);
    if (p == MAP_FAILED) bad_input(name + ": cannot map (" + std::strerror(errno) + ")");
    map_ = static_cast<std::byte*>(p);
    ::madvise(map_, map_bytes_, MADV_SEQUENTIAL);  // read-ahead for the streaming pass
    try {
        header_ = parse_npy_header({map_, map_bytes_}, name);
    } catch (...) {
        ::munmap(map_, map_bytes_);
        throw;
    }
}

MappedNpy::MappedNpy(MappedNpy&& other) noexcept
    : path_(std::move(other.path_)),
      map_(other.map_),
      map_bytes_(other.map_bytes_),
      header_(std::move(other.header_)),
      rows_(other.rows_),
      cols_(other.cols_),
      row_bytes_(other.row_bytes_) {
    other.map_ = nullptr;
}

MappedNpy::~MappedNpy() {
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
        bad_input(name + ": dtype is " + describe_dtype(h) + "; expected " + expected);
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
        throw std::invalid_argument("write_npy_f32: " + std::to_string(data.size()) +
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

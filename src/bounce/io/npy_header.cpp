// The .npy header (NumPy's format.py, versions 1.0-3.0): the Python literal of its dict parsed and
// its three fields checked, and the header written for a new array as np.save writes it.
#include <cctype>
#include <cstring>
#include <limits>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include "bounce/core/error.hpp"
#include "bounce/io/npy.hpp"

namespace bounce {

namespace {

constexpr std::string_view kMagic = "\x93NUMPY";
constexpr std::size_t kAlign = 64;         // numpy/lib/format.py: ARRAY_ALIGN
constexpr std::size_t kGrowthDigits = 21;  // numpy/lib/format.py: GROWTH_AXIS_MAX_DIGITS
constexpr int kMaxNesting = 32;            // a header is at most a few levels deep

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
            std::uint64_t next;
            if (__builtin_mul_overflow(v.magnitude, std::uint64_t(10), &next) ||
                next > std::numeric_limits<std::uint64_t>::max() - (peek() - '0'))
                fail("integer does not fit in 64 bits");
            v.magnitude = next + std::uint64_t(peek() - '0');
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

}  // namespace

std::string npy_describe_dtype(const NpyHeader& h) {
    if (h.structured) return excerpt(h.descr) + " (a structured dtype)";
    const std::string name = dtype_name(h.descr);
    std::string out = "'";  // appended in steps: GCC 12's -Wrestrict misfires on "'" + excerpt()
    out += excerpt(h.descr);
    out += "'";
    if (!name.empty()) out += " (" + name + ")";
    return out;
}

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

}  // namespace bounce

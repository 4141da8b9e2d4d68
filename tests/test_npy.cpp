// .npy reading and writing, and the atomic output files under them: bit-exact round trips, NumPy
// interoperability both ways, every malformed input refused with the file and the expectation
// named, and no partial output left by a failed write.
#include <signal.h>
#include <sys/resource.h>
#include <sys/stat.h>
#include <unistd.h>

#include <bit>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <random>
#include <string>
#include <vector>

#include "bounce/io/atomic_file.hpp"
#include "bounce/core/error.hpp"
#include "bounce/io/npy.hpp"
#include "support.hpp"

namespace fs = std::filesystem;
using bounce::Error;
using bounce::Exit;

using bounce::test::require_bad_input;
using bounce::test::TempDir;

namespace {

void write_file(const fs::path& path, const std::string& bytes) {
    std::ofstream(path, std::ios::binary).write(bytes.data(), std::streamsize(bytes.size()));
}

std::string read_file(const fs::path& path) {
    std::ifstream in(path, std::ios::binary);
    return {std::istreambuf_iterator<char>(in), {}};
}

// A .npy file built by hand, independently of bounce's writer: magic, version, little-endian
// length, the dict padded with spaces and '\n' to 64 bytes, then `data`.
std::string forge_npy(const std::string& dict, const std::string& data = "", int major = 1) {
    const std::size_t len_bytes = major == 1 ? 2 : 4;
    std::string header = dict;
    while ((8 + len_bytes + header.size() + 1) % 64 != 0) header += ' ';
    header += '\n';
    std::string out = "\x93NUMPY";
    out += char(major);
    out += char(0);
    for (std::size_t i = 0; i < len_bytes; ++i) out += char((header.size() >> (8 * i)) & 0xff);
    return out + header + data;
}

std::string f32_dict(const std::string& shape, const std::string& descr = "'<f4'",
                     const std::string& order = "False") {
    return "{'descr': " + descr + ", 'fortran_order': " + order + ", 'shape': " + shape + ", }";
}

// Floats of random bit patterns (NaNs with payloads, infinities, subnormals, both zeros) with the
// special values planted at the front so that every run has them.
std::vector<float> random_floats(std::size_t n, std::uint64_t seed) {
    std::mt19937_64 rng(seed);
    std::vector<float> v(n);
    for (auto& f : v) f = std::bit_cast<float>(std::uint32_t(rng()));
    const std::uint32_t specials[] = {0x80000000u, 0x00000001u, 0x007fffffu, 0x7fc00001u,
                                      0xffbfffffu, 0x7f800000u, 0xff800000u, 0x00000000u};
    for (std::size_t i = 0; i < std::size(specials) && i < n; ++i)
        v[i] = std::bit_cast<float>(specials[i]);
    return v;
}

bool same_bits(std::span<const float> a, std::span<const float> b) {
    return a.size() == b.size() &&
           (a.empty() || std::memcmp(a.data(), b.data(), a.size_bytes()) == 0);
}

// A Python with NumPy, or "" (the interop tests then skip): `python3` first, then the system one
// (a pyenv python3 on PATH may lack NumPy).
std::string python_with_numpy() {
    for (const char* py : {"python3", "/usr/bin/python3"})
        if (std::system((std::string(py) + " -c 'import numpy' >/dev/null 2>&1").c_str()) == 0)
            return py;
    return "";
}

int run_python(const std::string& py, const std::string& script) {
    return std::system((py + " -c '" + script + "'").c_str());
}

// Resident set size from /proc/self/statm, in bytes.
std::size_t resident_bytes() {
    std::ifstream statm("/proc/self/statm");
    std::size_t total = 0, resident = 0;
    statm >> total >> resident;
    return resident * std::size_t(::sysconf(_SC_PAGESIZE));
}

}  // namespace

TEST_CASE("npy: write then read gives back the same bits", "[npy]") {
    const std::uint64_t seed = bounce::test::seed();
    INFO("seed " << seed);
    const std::size_t rows = GENERATE(0, 1, 1000);
    const std::size_t cols = GENERATE(1, 3, 8);
    INFO("shape (" << rows << ", " << cols << ")");
    TempDir dir;
    const auto data = random_floats(rows * cols, seed);

    bounce::write_npy_f32(dir / "small.npy", data, rows, cols);
    {
        bounce::NpyWriter w(dir / "mapped.npy", rows, cols);
        std::copy(data.begin(), data.end(), w.floats().begin());
        w.commit();
    }
    // Both writers produce the same file, and NumPy's 64-byte data alignment.
    REQUIRE(read_file(dir / "small.npy") == read_file(dir / "mapped.npy"));
    for (const char* name : {"small.npy", "mapped.npy"}) {
        const auto npy = bounce::open_npy_f32(dir / name, cols);
        CHECK(npy.header().data_offset % 64 == 0);
        CHECK(npy.header().major == 1);
        CHECK(npy.rows() == rows);
        CHECK(same_bits(npy.floats(), data));
    }
}

TEST_CASE("npy: a wrong argument to the writer is bad input naming the file; nothing written",
          "[npy]") {
    TempDir dir;
    const std::string target = dir / "bad.npy";
    const std::vector<float> five(5);
    require_bad_input([&] { bounce::write_npy_f32(target, five, 2, 3); },
                      {target, "5 floats given for shape (2, 3)"});
    // rows * cols past 2^64 is refused as such, not wrapped around.
    require_bad_input([&] { bounce::write_npy_f32(target, five, std::size_t(1) << 40, 1 << 30); },
                      {target, "floats given for shape"});
    CHECK(dir.entries().empty());
}

TEST_CASE("npy: streaming through release() keeps resident memory bounded", "[npy]") {
    // 96 MiB of rays, written then read in 1 Mi-ray chunks of 12 MiB; without release() both passes
    // would leave all 96 MiB resident.
    const std::size_t rows = std::size_t(8) << 20, chunk = std::size_t(1) << 20;
    const std::size_t bound = 4 * chunk * 12;  // two chunks in flight, with slack
    TempDir dir;
    const auto before_write = resident_bytes();
    {
        bounce::NpyWriter w(dir / "big.npy", rows, 3);
        auto out = w.floats();
        for (std::size_t first = 0; first < rows; first += chunk) {
            for (std::size_t i = first; i < first + chunk; ++i)
                for (int c = 0; c < 3; ++c) out[3 * i + c] = float(i) + 0.25f * float(c);
            w.release(first, chunk);
            CHECK(resident_bytes() < before_write + bound);
        }
        w.commit();
    }
    auto npy = bounce::open_npy_f32(dir / "big.npy", 3);
    const auto before_read = resident_bytes();
    const auto in = npy.floats();
    std::size_t wrong = 0;
    for (std::size_t first = 0; first < rows; first += chunk) {
        for (std::size_t i = first; i < first + chunk; ++i)
            for (int c = 0; c < 3; ++c) wrong += in[3 * i + c] != float(i) + 0.25f * float(c);
        npy.release(first, chunk);
        CHECK(resident_bytes() < before_read + bound);
    }
    CHECK(wrong == 0);
    CHECK_THROWS_AS(npy.release(rows - 1, 2), std::out_of_range);
}

TEST_CASE("npy: files NumPy writes load, and files we write load in NumPy", "[npy][interop]") {
    const std::string py = python_with_numpy();
    if (py.empty()) {
        WARN("skipped: no python3 with numpy");
        return;
    }
    TempDir dir;
    const std::string d = dir.path.string();

    SECTION("NumPy's files, every header version, load with NumPy's values") {
        // Values i / 8 are exact in float32, so both sides compute them identically.
        REQUIRE(run_python(py,
                           "import numpy as np\n"
                           "a = (np.arange(30, dtype=np.float32) / np.float32(8)).reshape(10, 3)\n"
                           "np.save(\"" +
                               d +
                               "/v1.npy\", a)\n"
                               "np.save(\"" +
                               d +
                               "/empty.npy\", np.zeros((0, 3), np.float32))\n"
                               "for v in (2, 3):\n"
                               "    with open(\"" +
                               d +
                               "/v%d.npy\" % v, \"wb\") as f:\n"
                               "        np.lib.format.write_array(f, a, version=(v, 0))\n") == 0);
        for (const char* name : {"v1.npy", "v2.npy", "v3.npy"}) {
            INFO(name);
            const auto npy = bounce::open_npy_f32(dir / name, 3);
            REQUIRE(npy.rows() == 10);
            for (std::size_t i = 0; i < 30; ++i) CHECK(npy.floats()[i] == float(i) / 8);
        }
        CHECK(bounce::open_npy_f32(dir / "empty.npy", 3).rows() == 0);
    }

    SECTION("our file loads in NumPy bit for bit, and our header is the one np.save writes") {
        const std::uint64_t seed = bounce::test::seed();
        INFO("seed " << seed);
        const auto data = random_floats(300, seed);
        bounce::write_npy_f32(dir / "ours.npy", data, 100, 3);
        REQUIRE(run_python(
                    py,
                    "import numpy as np\n"
                    "a = np.load(\"" +
                        d +
                        "/ours.npy\", mmap_mode=\"r\")\n"
                        "assert a.dtype == np.float32 and a.shape == (100, 3), (a.dtype, a.shape)\n"
                        "open(\"" +
                        d +
                        "/raw.bin\", \"wb\").write(a.tobytes())\n"
                        "np.save(\"" +
                        d + "/theirs.npy\", np.zeros((100, 3), np.float32))\n") == 0);
        const std::string raw = read_file(dir / "raw.bin");
        REQUIRE(raw.size() == data.size() * 4);
        CHECK(std::memcmp(raw.data(), data.data(), raw.size()) == 0);
        // Byte-identical headers hold for NumPy >= 1.24, which pads for in-place growth.
        const std::string ours = read_file(dir / "ours.npy"),
                          theirs = read_file(dir / "theirs.npy");
        const std::string theirs_header = theirs.substr(0, theirs.size() - 1200);
        if (run_python(py,
                       "import numpy as np\n"
                       "assert hasattr(np.lib.format, \"GROWTH_AXIS_MAX_DIGITS\")") == 0)
            CHECK(ours.substr(0, ours.size() - 1200) == theirs_header);
        else
            WARN("header comparison skipped: NumPy older than 1.24");
    }
}

TEST_CASE("npy: headers NumPy accepts are accepted", "[npy]") {
    TempDir dir;
    const std::string data(24, '\0');  // (2, 3) zeros
    const std::string headers[] = {
        f32_dict("(2, 3)"),
        f32_dict("(2, 3)", "'|f4'"),
        f32_dict("(2, 3)", "'=f4'"),
        "{\"descr\": \"<f4\", \"fortran_order\": False, \"shape\": (2, 3)}",  // double quotes, no
                                                                              // comma
        "{'shape':(2,3),'fortran_order':False,'descr':'<f4'}",                // any key order
        "{ 'descr' :\t'<f4' ,\n 'fortran_order' : False , 'shape' : ( 2 , 3 , ) , }",
    };
    for (const auto& h : headers) {
        INFO(h);
        write_file(dir / "ok.npy", forge_npy(h, data));
        CHECK(bounce::open_npy_f32(dir / "ok.npy", 3).rows() == 2);
    }
    for (const int major : {2, 3}) {
        write_file(dir / "v.npy", forge_npy(f32_dict("(2, 3)"), data, major));
        CHECK(bounce::open_npy_f32(dir / "v.npy", 3).header().major == major);
    }

    // The general header parse keeps what later readers need: a structured dtype's field list.
    write_file(
        dir / "rec.npy",
        forge_npy(f32_dict("(2,)", "[('o', '<f4', (3,)), ('d', '<f4', (3,))]"), data + data));
    const bounce::MappedNpy rec(dir / "rec.npy");
    CHECK(rec.header().structured);
    CHECK(rec.header().descr == "[('o', '<f4', (3,)), ('d', '<f4', (3,))]");
    CHECK(rec.header().shape == std::vector<std::uint64_t>{2});
}

TEST_CASE("npy: a header too long for version 1.0 is written as 2.0", "[npy]") {
    // 1.0's length field has 16 bits; 30000 dimensions of "1, " need more than 65535 bytes.
    const std::vector<std::uint64_t> shape(30000, 1);
    const std::string header = bounce::make_npy_header("'<f4'", false, shape);
    REQUIRE(header.size() > 65535);
    CHECK(header.size() % 64 == 0);
    CHECK(header.back() == '\n');
    const auto h = bounce::parse_npy_header(std::as_bytes(std::span(header)), "long.npy");
    CHECK(h.major == 2);
    CHECK(h.data_offset == header.size());
    CHECK(h.shape == shape);
}

TEST_CASE("npy: every malformed input is refused, naming the file and what was expected", "[npy]") {
    TempDir dir;
    const fs::path path = dir / "dirs.npy";
    const std::string name = path.string();
    const auto open3 = [&] { bounce::open_npy_f32(path, 3); };
    const auto refuse = [&](const std::string& bytes, std::vector<std::string> parts) {
        write_file(path, bytes);
        parts.push_back(name + ": ");
        require_bad_input(open3, parts);
    };
    const std::string rows10(120, '\0');

    SECTION("missing file") {
        require_bad_input(open3, {name, "cannot open", "No such file or directory"});
    }
    SECTION("empty file") { refuse("", {"file is empty; expected a .npy file"}); }
    SECTION("bad magic") { refuse("\x93NUMPZ" + std::string(90, ' '), {"not a .npy file"}); }
    SECTION("unsupported version") {
        std::string bytes = forge_npy(f32_dict("(10, 3)"), rows10);
        bytes[6] = '\x04';
        refuse(bytes, {"version 4.0 is not supported; expected 1.0, 2.0 or 3.0"});
    }
    SECTION("header length beyond the file") {
        std::string bytes = forge_npy(f32_dict("(10, 3)"));
        bytes[8] = '\xff', bytes[9] = '\x7f';  // 32767 bytes of header in a 128-byte file
        refuse(bytes, {"header length field says 32767 bytes, but only 118 bytes follow it"});
    }
    SECTION("absurd header length") {
        std::string bytes = forge_npy(f32_dict("(10, 3)"), rows10, 2);
        bytes.replace(8, 4, "\x00\x00\x00\x40", 4);  // 1 GiB
        refuse(bytes, {"header length field says 1073741824 bytes; expected at most 1 MiB"});
    }
    SECTION("truncated data") {
        refuse(forge_npy(f32_dict("(10, 3)"), std::string(100, '\0')),
               {"needs 120 bytes of data, but the file has 100 bytes after its 128-byte header",
                "(truncated)"});
    }
    SECTION("trailing bytes") {
        refuse(forge_npy(f32_dict("(10, 3)"), std::string(130, '\0')), {"(10 trailing bytes)"});
    }
    SECTION("wrong dtypes") {
        refuse(forge_npy(f32_dict("(10, 3)", "'<f8'"), std::string(240, '\0')),
               {"dtype is '<f8' (float64); expected '<f4' (float32) of shape (n, 3)"});
        refuse(forge_npy(f32_dict("(10, 3)", "'>f4'"), rows10),
               {"dtype is '>f4' (big-endian float32); expected '<f4' (float32) of shape (n, 3)"});
        refuse(forge_npy(f32_dict("(10, 3)", "'<i4'"), rows10),
               {"dtype is '<i4' (int32); expected '<f4' (float32) of shape (n, 3)"});
        refuse(forge_npy(f32_dict("(10,)", "[('x', '<f4'), ('y', '<f4'), ('z', '<f4')]"), rows10),
               {"(a structured dtype); expected '<f4' (float32) of shape (n, 3)"});
    }
    SECTION("Fortran order") {
        refuse(forge_npy(f32_dict("(10, 3)", "'<f4'", "True"), rows10),
               {"fortran_order is True; expected False (C order) for '<f4' (float32) of shape (n, "
                "3)"});
    }
    SECTION("wrong shapes") {
        refuse(forge_npy(f32_dict("(30,)"), rows10),
               {"shape is (30,); expected '<f4' (float32) of shape (n, 3)"});
        refuse(forge_npy(f32_dict("(10, 4)"), std::string(160, '\0')),
               {"shape is (10, 4); expected"});
        refuse(forge_npy(f32_dict("(10, 3, 1)"), rows10), {"shape is (10, 3, 1); expected"});
        refuse(forge_npy(f32_dict("()"), std::string(4, '\0')), {"shape is (); expected"});
    }
    SECTION("forged huge shapes allocate nothing") {
        refuse(forge_npy(f32_dict("(4611686018427387904, 3)")),
               {"shape (4611686018427387904, 3) of float32 needs more than 2^64 bytes of data",
                "the file has 0 bytes after its 128-byte header"});
        refuse(forge_npy(f32_dict("(1099511627776, 3)"), rows10),
               {"needs 13194139533312 bytes of data, but the file has 120 bytes", "(truncated)"});
        refuse(forge_npy(f32_dict("(99999999999999999999, 3)")),
               {"integer does not fit in 64 bits"});
    }
    SECTION("header dicts NumPy would not accept") {
        const std::pair<std::string, std::string> cases[] = {
            {"{'descr': '<f4', 'fortran_order': False}", "has no 'shape' key"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (10, 3), 'x': 1}",
             "unexpected key 'x'; expected exactly 'descr', 'fortran_order' and 'shape'"},
            {"{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (10, 3)}",
             "the key 'descr' twice"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (10, 3)", "expected ',' or '}'"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (10)}",
             "shape is (10); expected a tuple of non-negative integers"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (-10, 3)}",
             "shape is (-10, 3); expected a tuple of non-negative integers"},
            {"{'descr': '<f4', 'fortran_order': 0, 'shape': (10, 3)}",
             "fortran_order is 0; expected True or False"},
            {"{'descr': 4, 'fortran_order': False, 'shape': (10, 3)}",
             "descr is 4; expected a dtype"},
            {"{'descr': '<f4, 'fortran_order': False, 'shape': (10, 3)}", "expected ',' or '}'"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (10L, 3)}",
             "expected a plain decimal integer"},
            {"{'descr': '<f4', 'fortran_order': False, 'shape': (10, 3)} x",
             "unexpected text after the header dictionary"},
            {"[1, 2]", "the .npy header is [1, 2]; expected a dictionary"},
        };
        for (const auto& [dict, expected] : cases) {
            INFO(dict);
            refuse(forge_npy(dict, rows10), {expected});
        }
    }
}

TEST_CASE("AtomicFile: a target name of 255 bytes gets a temporary that fits NAME_MAX",
          "[npy][atomic]") {
    TempDir dir;
    for (std::size_t length : {250, 255}) {
        const fs::path target = dir.path / std::string(length, 'a');
        {
            bounce::AtomicFile f(target);
            CHECK(f.temp_path().parent_path() == dir.path);
            CHECK(f.temp_path().filename().string().size() <= 255);
            f.write(std::as_bytes(std::span("new", 3)));
            f.commit();
        }
        CHECK(read_file(target) == "new");
        {
            bounce::AtomicFile f(target);  // not committed: the temporary goes, the target stays
        }
        CHECK(read_file(target) == "new");
        fs::remove(target);
        CHECK(dir.entries().empty());
    }
    // And through the CLI-facing writers.
    const fs::path npy = dir.path / (std::string(246, 'b') + ".npy");
    bounce::write_npy_f32(npy, std::vector<float>(6, 1.0f), 2, 3);
    CHECK(bounce::open_npy_f32(npy, 3).rows() == 2);
}

TEST_CASE("AtomicFile: a failed write leaves no file and an existing target untouched",
          "[npy][atomic]") {
    TempDir dir;
    const fs::path target = dir / "out.bin";
    const auto fail_midway = [&] {
        bounce::AtomicFile f(target);
        f.write(std::as_bytes(std::span("new", 3)));
        throw std::runtime_error("writer failed");
    };

    SECTION("no target before: nothing after, not even the temporary") {
        CHECK_THROWS_WITH(fail_midway(), "writer failed");
        CHECK(dir.entries().empty());
        CHECK_THROWS(bounce::write_atomically(target, [](const fs::path& temp) {
            std::ofstream(temp) << "partial";
            throw std::runtime_error("writer failed");
        }));
        CHECK(dir.entries().empty());
        {
            bounce::NpyWriter w(target, 10, 3);  // never committed
        }
        CHECK(dir.entries().empty());
    }
    SECTION("an existing target keeps its bytes until a commit replaces them") {
        write_file(target, "old");
        CHECK_THROWS(fail_midway());
        CHECK(read_file(target) == "old");
        CHECK(dir.entries() == std::vector<std::string>{"out.bin"});
        bounce::write_atomically(target,
                                 [](const fs::path& temp) { std::ofstream(temp) << "new"; });
        CHECK(read_file(target) == "new");
        CHECK(dir.entries() == std::vector<std::string>{"out.bin"});
    }
    SECTION("the committed file has the usual permissions, not mkstemp's 0600") {
        const mode_t mask = ::umask(022);
        ::umask(mask);
        bounce::AtomicFile f(target);
        f.commit();
        struct stat st {};
        REQUIRE(::stat(target.c_str(), &st) == 0);
        CHECK((st.st_mode & 0777) == (0666 & ~mask));
    }
    SECTION("errors name the target and the system's reason") {
        try {
            bounce::AtomicFile f(fs::path(dir / "no-such-dir") / "out.bin");
            FAIL("no error");
        } catch (const Error& e) {
            CHECK(e.code() == Exit::io);
            CHECK_THAT(e.what(), Catch::Contains((fs::path(dir / "no-such-dir") / "out.bin").string()) &&
                                     Catch::Contains("No such file or directory"));
        }
        fs::create_directory(dir / "sub");
        CHECK_THROWS_WITH(bounce::AtomicFile(dir / "sub"), Catch::Contains("is a directory"));
    }
}

TEST_CASE("AtomicFile: a write the disk refuses is an io error and leaves nothing",
          "[npy][atomic]") {
    // RLIMIT_FSIZE makes writes past 64 KiB fail (EFBIG) the way a full disk fails them (ENOSPC).
    struct FileSizeLimit {
        rlimit saved{};
        void (*old_handler)(int);
        FileSizeLimit() : old_handler(::signal(SIGXFSZ, SIG_IGN)) {
            ::getrlimit(RLIMIT_FSIZE, &saved);
            rlimit small = saved;
            small.rlim_cur = 64 * 1024;
            ::setrlimit(RLIMIT_FSIZE, &small);
        }
        ~FileSizeLimit() {
            ::setrlimit(RLIMIT_FSIZE, &saved);
            ::signal(SIGXFSZ, old_handler);
        }
    };
    TempDir dir;
    const fs::path target = dir / "out.npy";
    const std::vector<float> big(3 * 10000);
    const auto expect_io = [&](auto&& write) {
        try {
            write();
            FAIL("no error");
        } catch (const Error& e) {
            INFO(e.what());
            CHECK(e.code() == Exit::io);
            CHECK_THAT(e.what(),
                       Catch::Contains(target.string()) && Catch::Contains("File too large"));
        }
        CHECK(dir.entries().empty());
    };
    const FileSizeLimit limit;
    expect_io([&] { bounce::write_npy_f32(target, big, 10000, 3); });
    expect_io([&] { bounce::NpyWriter(target, 10000, 3); });
}

// The reflection models of the accuracy API: what each variant's kernel computes, bit for bit, and
// the exact reflection it approximates (docs/ACCURACY.md §9-§14).
#include "bounce/accuracy/accuracy.hpp"

#include <bit>
#include <cmath>
#include <limits>

#include "bounce/accuracy/internal.hpp"

namespace bounce::accuracy {

using namespace internal;

std::optional<Model> model_for(std::string_view variant) {
    if (variant == "f32") return Model::f32;
    if (variant == "f32-normalize") return Model::f32_normalize;
    if (variant == "f64") return Model::f64;
    if (variant == "f16") return Model::f16;
    if (variant == "oct32") return Model::oct32;
    if (variant == "oct32-precise") return Model::oct32_precise;
    return std::nullopt;
}

long double ulp_f16(long double x) {
    x = std::fabs(x);
    if (!(x >= 0x1p-14L)) return 0x1p-24L;  // half's subnormal spacing (and zero, NaN)
    int e = 0;
    std::frexp(x, &e);  // x = f 2^e, f in [0.5, 1): the binade starts at 2^(e-1), 11 bits
    return std::ldexp(1.0L, e - 1 - 10);
}

V3f half_round_trip(V3f v) {
    const auto rt = [](float x) { return ref::half_to_float(ref::float_to_half(x)); };
    return {rt(v.x), rt(v.y), rt(v.z)};
}

namespace {


// f16 (§13): the float API's round trip; with `policy`, the kernel's NaN for a non-finite half
// input.
V3f f16_round_trip(V3f d, V3f n, bool policy) {
    const V3f hd = half_round_trip(d), hn = half_round_trip(n);
    if (policy && (!ref::finite(hd) || !ref::finite(hn))) return {kNaN, kNaN, kNaN};
    return half_round_trip(ref::reflect<float>(hd, hn));
}

// oct32 (§14): the kernel's word for the stored D and N; oct32-precise encodes R to the nearest
// corner of its cell.
std::uint32_t oct32_kernel_word(Model model, std::uint32_t ed, std::uint32_t en) {
    const V3f r = ref::reflect_unnormalized(ref::oct_decode(ed), ref::oct_decode(en));
    return model == Model::oct32_precise ? ref::oct_encode_corner(r) : ref::oct_encode(r);
}

}  // namespace

V3f oct_unit(std::uint32_t e) {
    const V3f v = ref::oct_decode(e);
    const float inv = 1.0f / std::sqrt(ref::dot(v, v));
    return {v.x * inv, v.y * inv, v.z * inv};
}

V3f oct_round_trip(V3f v) { return oct_unit(ref::oct_encode_precise(v)); }

bool in_contract(Model, V3f, V3f) { return true; }

V3l exact_reflect(Model model, V3f d, V3f n) {
    V3l D = wide(d);
    V3l N = wide(n);
    if (model == Model::f32_normalize || is_oct(model)) {
        const L len = norml(N);
        if (len == 0) return {NAN, NAN, NAN};
        N = {N.x / len, N.y / len, N.z / len};
    }
    if (is_oct(model)) {  // directions only: the mirror of D/|D|
        const L len = norml(D);
        if (len == 0) return {NAN, NAN, NAN};
        D = {D.x / len, D.y / len, D.z / len};
    }
    const L c = dotl(D, N);
    return {D.x - 2 * c * N.x, D.y - 2 * c * N.y, D.z - 2 * c * N.z};
}

V3f scalar_reference(Model model, V3f d, V3f n) {
    switch (model) {
        case Model::f32:
            return ref::reflect<float>(d, n);
        case Model::f32_normalize:
            return ref::reflect<float>(d, ref::normalize<float>(n));
        case Model::f64:
            return static_cast<V3f>(ref::reflect<double>(V3d(d), V3d(n)));
        case Model::f16:
            return f16_round_trip(d, n, false);
        case Model::oct32:
        case Model::oct32_precise:
            return oct_unit(oct32_kernel_word(model, ref::oct_encode_precise(d),
                                              ref::oct_encode_precise(n)));
    }
    return {};
}

V3f kernel_model(Model model, V3f d, V3f n) {
    if (model == Model::f16) return f16_round_trip(d, n, true);         // §13
    if (is_oct(model)) {  // §14: the host's policy, no guard
        if (!ref::oct_has_direction(d) || !ref::oct_has_direction(n)) return {kNaN, kNaN, kNaN};
        return scalar_reference(model, d, n);
    }
    if (!ref::finite(d) || !ref::finite(n)) return {kNaN, kNaN, kNaN};  // §10
    if (model == Model::f64) return scalar_reference(model, d, n);      // double needs no guard
    const V3f nn = model == Model::f32_normalize ? ref::normalize<float>(n) : n;
    if (max_abs(d) >= kGuardThreshold) return 4.0f * ref::reflect<float>(0.25f * d, nn);  // §7
    return ref::reflect<float>(d, nn);
}

std::array<std::uint16_t, 3> f16_kernel_halves(const std::array<std::uint16_t, 3>& d,
                                               const std::array<std::uint16_t, 3>& n) {
    const V3f hd{ref::half_to_float(d[0]), ref::half_to_float(d[1]), ref::half_to_float(d[2])};
    const V3f hn{ref::half_to_float(n[0]), ref::half_to_float(n[1]), ref::half_to_float(n[2])};
    if (!ref::finite(hd) || !ref::finite(hn)) return {0x7e00, 0x7e00, 0x7e00};
    const V3f r = ref::reflect<float>(hd, hn);
    return {ref::float_to_half(r.x), ref::float_to_half(r.y), ref::float_to_half(r.z)};
}

std::uint32_t oct32_kernel(std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(Model::oct32, d, n);
}
std::uint32_t oct32_precise_kernel(std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(Model::oct32_precise, d, n);
}
std::uint32_t oct_kernel(Model model, std::uint32_t d, std::uint32_t n) {
    return oct32_kernel_word(model, d, n);
}

bool same_bits(float a, float b) {
    return std::bit_cast<std::uint32_t>(a) == std::bit_cast<std::uint32_t>(b) ||
           (std::isnan(a) && std::isnan(b));
}
bool same_bits(V3f a, V3f b) {
    return same_bits(a.x, b.x) && same_bits(a.y, b.y) && same_bits(a.z, b.z);
}

}  // namespace bounce::accuracy

// Times reflect kernels and the probes of oct32_probes.cl round-robin in one process (15 launches
// each at 2^24 rays, median of the last 13, profiling events) and prints each one's Mrays/s and its
// ratio to the first kernel named. Arguments: name:rays_per_work_item:local_size ...
// Build and run from the repository root, after building the library in build/:
//   mkdir -p /tmp/probes && cp -r kernels/. /tmp/probes/ &&
//   cat kernels/reflect.cl bench/probes/oct32_probes.cl > /tmp/probes/exp.cl &&
//   g++ -O2 -std=c++20 -Isrc -Ikernels -DCL_TARGET_OPENCL_VERSION=120 bench/probes/oct32_probes.cpp \
//       build/libbounce.a -lOpenCL -fopenmp -ltinyobjloader -o /tmp/probes/run &&
//   BOUNCE_KERNEL_DIR=/tmp/probes /tmp/probes/run reflect_f32_aos:16:16 reflect_oct32_aos:16:16 \
//       reflect_oct32_precise_aos:16:16 exp_nostream:16:16 exp_copy12:16:16 \
//       exp_copy12_stream_aos:16:16 exp_mul2_aos:16:16
// (f32 takes 16 rays a work-item: reflect_f32_aos:16:16. Names with "f16" get
// half buffers, names starting reflect_f32 or exp_f32 float buffers, the rest octahedral words.)
#include <bounce/core/runtime.hpp>
#include <bounce/reflect/reflect.hpp>
#include <bounce/reference/reference.hpp>
#include <cstdlib>
#include <algorithm>
#include <cstdio>
#include <random>
#include <vector>
#include <string>
using namespace bounce;
int main(int argc, char** argv) {
    auto rt = Runtime::open();
    cl::Program p = rt->program("exp");
    const size_t rays = size_t(1) << 24;
    auto& ctx = rt->context();
    auto& q = rt->queue(0);
    std::vector<uint32_t> w(rays);
    std::mt19937 g(1);
    // PROBE_VALID=1: the words of random unit vectors (as the bench stores them), else random words.
    const bool valid = std::getenv("PROBE_VALID") != nullptr;
    const auto fill = [&] {
        std::normal_distribution<float> nd;
        for (auto& x : w)
            x = valid ? ref::oct_encode_precise({nd(g), nd(g), nd(g)}) : uint32_t(g());
    };
    fill();
    cl::Buffer od(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 4, w.data());
    fill();
    cl::Buffer on(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 4, w.data());
    cl::Buffer orr(ctx, CL_MEM_READ_WRITE, rays * 4);
    std::vector<float> f(rays * 3);
    for (auto& x : f) x = std::uniform_real_distribution<float>(-1, 1)(g);
    cl::Buffer fd(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 12, f.data());
    cl::Buffer fn(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 12, f.data());
    cl::Buffer fr(ctx, CL_MEM_READ_WRITE, rays * 12);
    // f16 kernels (a name with "f16"): halves of the floats above
    std::vector<uint16_t> h(rays * 3);
    for (size_t k = 0; k < h.size(); ++k) h[k] = ref::float_to_half(f[k]);
    cl::Buffer hd(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 6, h.data());
    cl::Buffer hn(ctx, CL_MEM_READ_WRITE | CL_MEM_COPY_HOST_PTR, rays * 6, h.data());
    cl::Buffer hr(ctx, CL_MEM_READ_WRITE, rays * 6);
    struct K { std::string name; size_t per, local; bool f32; };
    std::vector<K> ks;
    std::vector<std::string> names(argv + 1, argv + argc);
    for (auto& a : names) {
        // name:per:local
        auto c1 = a.find(':'), c2 = a.find(':', c1 + 1);
        ks.push_back({a.substr(0, c1), std::stoul(a.substr(c1 + 1, c2 - c1 - 1)), std::stoul(a.substr(c2 + 1)), (a.rfind("reflect_f32", 0) == 0 || a.rfind("exp_f32", 0) == 0)});
    }
    std::vector<std::vector<double>> t(ks.size());
    std::vector<cl::Kernel> kk;
    for (auto& k : ks) {
        cl::Kernel kern(p, k.name.c_str());
        if (k.name.find("f16") != std::string::npos) { kern.setArg(0, hd); kern.setArg(1, hn); kern.setArg(2, hr); }
        else if (k.f32) { kern.setArg(0, fd); kern.setArg(1, fn); kern.setArg(2, fr); }
        else { kern.setArg(0, od); kern.setArg(1, on); kern.setArg(2, orr); }
        kk.push_back(kern);
    }
    for (int rep = 0; rep < 15; ++rep)
        for (size_t j = 0; j < ks.size(); ++j) {
            cl::Event e;
            q.enqueueNDRangeKernel(kk[j], cl::NullRange, cl::NDRange(rays / ks[j].per), cl::NDRange(ks[j].local), nullptr, &e);
            e.wait();
            if (rep >= 2) t[j].push_back(event_seconds(e));
        }
    double base = 0;
    for (size_t j = 0; j < ks.size(); ++j) {
        auto v = t[j]; std::sort(v.begin(), v.end());
        double med = v[v.size() / 2];
        double mr = rays / med / 1e6;
        if (j == 0) base = mr;
        std::printf("%-28s per %2zu local %4zu: %8.1f Mrays/s  x%.2f  (%.2f ms)\n", ks[j].name.c_str(), ks[j].per, ks[j].local, mr, mr / base, med * 1e3);
    }
}

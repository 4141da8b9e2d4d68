// Two builds of the render kernels in one process: renderer A from the embedded kernels, B from the
// kernel files in $AB_DIR (a copy of kernels/ with a change), frames of the two alternated (ABBA) at
// 1920x1080 on the default scene, the median of each stage, and how many of the last frames' pixels
// differ. The shade stage reads within about +-3% when A and B are the same kernels; finish does not
// (+-30%), so only shade is compared this way. Arguments: frames (default 15), a scene file.
// AB_CHUNK_A, AB_CHUNK_B: the renderers' RenderOptions::chunk_pixels (default: the whole frame).
// Build and run from the repository root, after building the library in build/:
//   g++ -O2 -std=c++20 -Isrc -Ikernels -DCL_TARGET_OPENCL_VERSION=120 bench/probes/render_ab.cpp \
//       build/libbounce.a \
//       -lOpenCL -fopenmp -ltinyobjloader -lOpenEXR-3_1 -lOpenEXRCore-3_1 -lIex-3_1 -lImath-3_1 -lpng \
//       -o /tmp/render_ab &&
//   mkdir -p /tmp/kb && cp -r kernels/. /tmp/kb/ && (edit /tmp/kb/render.cl) &&
//   AB_DIR=/tmp/kb /tmp/render_ab 20
#include <bounce/render/render.hpp>
#include <bounce/render/render_scene.hpp>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <vector>

using namespace bounce;

static double median(std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
}

int main(int argc, char** argv) {
    const int frames = argc > 1 ? std::atoi(argv[1]) : 15;
    const char* bdir = std::getenv("AB_DIR");
    if (!bdir || frames < 1) {
        std::fprintf(stderr, "usage: AB_DIR=kernel-dir render_ab [frames] [scene.json]\n");
        return 2;
    }
    const RenderScene scene = argc > 2 ? load_render_scene(argv[2]) : default_render_scene();
    unsetenv("BOUNCE_KERNEL_DIR");
    Renderer A(Runtime::open(), scene);  // each its own runtime: programs are cached per runtime
    setenv("BOUNCE_KERNEL_DIR", bdir, 1);
    Renderer B(Runtime::open(), scene);
    RenderOptions o;
    o.width = 1920, o.height = 1080;
    RenderOptions oa = o, ob = o;
    if (const char* c = std::getenv("AB_CHUNK_A")) oa.chunk_pixels = std::strtoul(c, nullptr, 10);
    if (const char* c = std::getenv("AB_CHUNK_B")) ob.chunk_pixels = std::strtoul(c, nullptr, 10);
    RenderImage ia, ib;
    A.render(oa, ia), B.render(ob, ib);  // warm-up
    std::vector<double> frame[2], shade[2], finish[2], camera[2], isect[2];
    for (int k = 0; k < frames; ++k)
        for (int j = 0; j < 2; ++j) {
            const int w = (k & 1) ? 1 - j : j;
            RenderStats s;
            (w ? B : A).render(w ? ob : oa, w ? ib : ia, &s);
            frame[w].push_back(s.seconds), shade[w].push_back(s.shade);
            finish[w].push_back(s.finish), camera[w].push_back(s.camera);
            isect[w].push_back(s.intersect());
        }
    std::size_t differ = 0;
    for (std::size_t i = 0; i < ia.rgb.size(); ++i) differ += ia.rgb[i] != ib.rgb[i];
    for (int w = 0; w < 2; ++w)
        std::printf("%c frame %.4f isect %.4f camera %.4f shade %.4f finish %.4f\n", w ? 'B' : 'A',
                    median(frame[w]), median(isect[w]), median(camera[w]), median(shade[w]),
                    median(finish[w]));
    std::printf("B/A shade %.3f, frame %.3f; pixels differing %zu of %zu\n",
                median(shade[1]) / median(shade[0]), median(frame[1]) / median(frame[0]), differ,
                ia.rgb.size());
}

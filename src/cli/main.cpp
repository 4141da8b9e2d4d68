#include <iostream>
#include "bounce/reflect.hpp"
#include "bounce/error.hpp"
int main() {
    try {
        auto rt = bounce::Runtime::open();
        std::cout << rt->info().name << "\n";
        bounce::Reflector r(rt, "f32");
        std::vector<float> d(30, 1.0f), n(30, 0.0f), o(30);
        for (int i = 0; i < 10; ++i) n[3*i+2] = 1;
        auto st = r.reflect(d, n, o);
        std::cout << o[0] << " " << o[1] << " " << o[2] << " " << st.kernel_seconds << "\n";
    } catch (const bounce::Error& e) { std::cerr << e.what() << "\n"; return int(e.code()); }
}

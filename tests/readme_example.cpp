#include <bounce/reflect/reflect.hpp>
#include <vector>

int main() {
    auto runtime = bounce::Runtime::open();  // --device's rules: $BOUNCE_DEVICE, else the first CPU
    bounce::Reflector reflector(runtime, "f32");
    std::vector<float> dirs{1, -1, 0}, normals{0, 1, 0}, out(3);  // packed xyz, one ray per triple
    bounce::ReflectStats stats = reflector.reflect(dirs, normals, out);
    return out == std::vector<float>{1, 1, 0} && stats.non_finite == 0 ? 0 : 1;
}

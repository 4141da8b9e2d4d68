// A libFuzzer program for one reader: BOUNCE_FUZZ_TARGET names the entry (entries.hpp). Besides
// crashes, leaks and hangs, which libFuzzer and the sanitizers catch, a breach of the readers'
// error contract (run_one's message) aborts, so libFuzzer keeps the input as a crash.
#include <cstdio>
#include <cstdlib>

#include "entries.hpp"

extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
    static const bounce::fuzz::Target target = bounce::fuzz::target_from_name(BOUNCE_FUZZ_TARGET);
    const std::string breach = bounce::fuzz::run_one(target, {data, size}).breach;
    if (!breach.empty()) {
        std::fprintf(stderr, "bounce fuzz %s: the reader broke its error contract: %s\n",
                     BOUNCE_FUZZ_TARGET, breach.c_str());
        std::abort();
    }
    return 0;
}

#!/usr/bin/env python3
"""The NumPy peer of `bounce bench reflect`: R = D - 2(D.N)N on float32 (n, 3) arrays.

`bounce bench reflect` embeds this file and runs it with /usr/bin/python3 (else python3); it can also
be run by hand, e.g. `/usr/bin/python3 bench/numpy_peer.py --sizes 1000 16777216 --target-time 0.3`.

Two honest NumPy forms of the formula are timed at every size, and the faster one is reported with
its name. Both round the same way (einsum's float32 dot, then 2c exactly, (2c)N, D - (2c)N), so they
give the same bits:
  expression:  R = D - 2*np.einsum('ij,ij->i', D, N)[:, None]*N   (temporaries allocated per call)
  out=:        the same steps into preallocated c and R (no allocation inside the timed call)

Timing follows bench/timing.hpp: one warm-up call, a probe that calibrates the repeat count to the
target time (clamped to [min, max] repeats), then the median of the repeats (time.perf_counter).

With --accuracy D.f32 N.f32 R.f32 it also reads raw float32 xyz triples, reflects them with the
reported form and writes R, so that the caller can measure NumPy's error with its own code.

Prints one JSON object on stdout; if NumPy cannot be imported, {"error": "..."} and exit status 3.
"""
import argparse
import json
import platform
import sys
import time


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="*", default=[1 << 24], help="rays per batch")
    p.add_argument("--target-time", type=float, default=0.3, help="seconds of repeats per form")
    p.add_argument("--min-repeats", type=int, default=5)
    p.add_argument("--max-repeats", type=int, default=1000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--accuracy", nargs=3, metavar=("D", "N", "R"),
                   help="raw float32 xyz files: reflect D about N into R with the reported form")
    a = p.parse_args()
    try:
        import numpy as np
    except ImportError as e:
        print(json.dumps({"error": "numpy cannot be imported by %s: %s" % (sys.executable, e)}))
        return 3

    def expression(D, N, c, R):
        return D - 2 * np.einsum("ij,ij->i", D, N)[:, None] * N

    def preallocated(D, N, c, R):
        np.einsum("ij,ij->i", D, N, out=c)
        c *= 2
        np.multiply(N, c[:, None], out=R)
        np.subtract(D, R, out=R)
        return R

    forms = {
        "expression": ("D - 2*np.einsum('ij,ij->i', D, N)[:,None]*N", expression),
        "out=": ("np.einsum('ij,ij->i', D, N, out=c); c *= 2; "
                 "np.multiply(N, c[:,None], out=R); np.subtract(D, R, out=R)", preallocated),
    }

    def measure(f):
        f()  # warm-up: page faults, caches
        t0 = time.perf_counter()
        f()
        probe = max(time.perf_counter() - t0, 1e-9)
        reps = min(max(int(a.target_time / probe), a.min_repeats), a.max_repeats)
        ts = []
        for _ in range(reps):
            t0 = time.perf_counter()
            f()
            ts.append(time.perf_counter() - t0)
        ts.sort()
        med = ts[reps // 2] if reps % 2 else 0.5 * (ts[reps // 2 - 1] + ts[reps // 2])
        return med, ts[0], reps

    def unit(rng, n):
        v = rng.standard_normal((n, 3), dtype=np.float32)
        v /= np.linalg.norm(v, axis=1, keepdims=True)
        return v

    rng = np.random.default_rng(a.seed)
    results = []
    for n in a.sizes:
        print("numpy peer: %d rays" % n, file=sys.stderr, flush=True)
        D, N = unit(rng, n), unit(rng, n)
        c, R = np.empty(n, np.float32), np.empty((n, 3), np.float32)
        timed = {}
        for name, (_, f) in forms.items():
            med, best, reps = measure(lambda: f(D, N, c, R))
            timed[name] = {"median_s": med, "min_s": best, "repeats": reps}
        fastest = min(timed, key=lambda k: timed[k]["median_s"])
        results.append(dict(rays=n, form=fastest, forms=timed, **timed[fastest]))
        del D, N, c, R

    out = {
        "numpy": np.__version__,
        "python": platform.python_version(),
        "executable": sys.executable,
        "forms": {k: v[0] for k, v in forms.items()},
        "results": results,
    }
    if a.accuracy:
        D = np.fromfile(a.accuracy[0], dtype=np.float32).reshape(-1, 3)
        N = np.fromfile(a.accuracy[1], dtype=np.float32).reshape(-1, 3)
        # The form timed at the largest size: the one a user would pick.
        name = results[-1]["form"] if results else "expression"
        c, R = np.empty(len(D), np.float32), np.empty(D.shape, np.float32)
        forms[name][1](D, N, c, R).astype(np.float32).tofile(a.accuracy[2])
        out["accuracy_form"] = name
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

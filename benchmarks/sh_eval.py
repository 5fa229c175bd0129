"""Speed of the SH kernels the bake and the renderer call.

    .venv/bin/python benchmarks/sh_eval.py

Prints directions per second of ``sh.eval_basis`` (fast polynomial path and
the general recurrence, float32 and float64; best of 3 runs), the latlong
projection of a 1024×2048 environment, the tripling tensor's build time and
the TPFL matrix. The ratio ``fast / general`` is measured in the same run.
"""

import time

import numpy as np

from prtusd.shmath import latlong, sh, triple


def best_of(fn, runs=3):
    best = float("inf")
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def main() -> None:
    rng = np.random.default_rng(0)
    d = rng.normal(size=(2_000_000, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rates = {}
    for bands, dtype, method in [(5, np.float32, "auto"), (5, np.float32, "general"), (5, np.float64, "auto"),
                                 (5, np.float64, "general"), (16, np.float64, "auto")]:
        n = len(d) if bands <= 5 else 200_000
        dirs = d[:n].astype(dtype)
        out = np.empty((n, bands * bands), dtype)
        sh.eval_basis(dirs[:1000], bands, dtype, method=method)
        t = best_of(lambda: sh.eval_basis(dirs, bands, dtype, method=method, out=out))
        rates[(bands, np.dtype(dtype).name, method)] = n / t
        print(f"eval_basis B={bands:<2} {np.dtype(dtype).name:<8} {method:<8} {n / t / 1e6:7.2f} M dirs/s")
    for dt in ("float32", "float64"):
        print(f"fast/general ratio ({dt}, B=5): {rates[(5, dt, 'auto')] / rates[(5, dt, 'general')]:.2f}")
    img = rng.random((1024, 2048, 3)).astype(np.float32)
    print(f"project_latlong 1024x2048x3 B=5: {best_of(lambda: latlong.project_latlong(img, np.eye(3), 5), 1):.2f} s")
    for bands in (5, 8, 10):
        triple.tripling.cache_clear()
        triple._tripling_dense_cached.cache_clear()
        t = time.perf_counter()
        tr = triple.tripling(bands)
        print(f"tripling({bands}): nnz={tr.nnz} {time.perf_counter() - t:.3f} s")
    light = rng.normal(size=(25, 3))
    t = best_of(lambda: [triple.tpfl_matrix(light) for _ in range(100)], 1)
    print(f"tpfl_matrix B=5 RGB: {t * 10:.3f} ms")


if __name__ == "__main__":
    main()

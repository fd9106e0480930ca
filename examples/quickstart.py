"""Plan a path on built-in environment 1 and save a picture of it.

Run:  python examples/quickstart.py [--out quickstart.png] [--scene 1]
"""

import argparse
import time

import jax

import jaxabc


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--scene", type=int, default=1, help="built-in environment 1..4")
    ap.add_argument("--out", default="quickstart.png", help="where to save the PNG")
    args = ap.parse_args()

    scene = jaxabc.scenes.paper(args.scene)
    config = jaxabc.Config()

    t0 = time.perf_counter()
    result = jaxabc.solve(scene, key=jax.random.key(0), config=config)
    result.length.block_until_ready()
    compile_and_run = time.perf_counter() - t0

    t0 = time.perf_counter()
    result = jaxabc.solve(scene, key=jax.random.key(0), config=config)
    result.length.block_until_ready()
    run = time.perf_counter() - t0

    print(f"scene        : built-in environment {args.scene} ({scene.shape[0]}x{scene.shape[1]})")
    print(f"length       : {float(result.length):.3f} cells "
          f"(8-connected grid route: {float(result.grid_length):.3f})")
    print(f"feasible     : {bool(result.feasible)} "
          f"(certified clearance {float(result.clearance):.3f} >= margin "
          f"{float(scene.margin):.2f})")
    print(f"evaluations  : {int(result.evaluations)}")
    print(f"time         : {run * 1e3:.1f} ms per solve after compilation "
          f"(first call incl. compilation: {compile_and_run:.2f} s)")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from jaxabc import plot

    ax = plot.plot(scene, result, title=f"jaxabc: environment {args.scene}")
    ax.figure.savefig(args.out, dpi=120, bbox_inches="tight")
    plt.close(ax.figure)
    print(f"saved        : {args.out}")


if __name__ == "__main__":
    main()

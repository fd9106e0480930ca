"""solve_batch sharded over 1, 2, ... devices: scaling and agreement.

    python benchmarks/devices.py [--batch 256] [--devices 1,2] [--repeats 3] [--md out.md]

On a CPU each device count runs in its own process with
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` (XLA runs most of a CPU program on
one thread per device, so host devices are how one process uses several cores); on a GPU
host the real devices are used (``--devices`` up to ``len(jax.devices())``). The batch is
random 20x20 scenes at the default config; the table gives the median time after
compilation, the speed-up over one device, and how far each run's lengths are from the
one-device run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent


def child(args):
    import jax
    import numpy as np

    sys.path.insert(0, str(HERE))
    import _util

    import jaxabc

    n = args.child
    devs = jax.local_devices()
    if len(devs) < n:
        raise SystemExit(f"need {n} devices, have {len(devs)}")
    scenes = jaxabc.scenes.random_batch(jax.random.key(args.seed), args.batch, (20, 20),
                                        (0.1, 0.3))
    keys = jax.random.split(jax.random.key(0), args.batch)
    cfg = jaxabc.Config()
    comp, run, res = _util.timed(
        lambda s, k: jaxabc.solve_batch(s, k, cfg, devices=n, chunk=args.batch), scenes, keys,
        repeats=args.repeats)
    print(json.dumps({"devices": n, "compile": comp, "run": run, "platform": devs[0].platform,
                      "machine": _util.machine(),
                      "length": np.asarray(res.length).tolist(),
                      "feasible": np.asarray(res.feasible).tolist()}))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--devices", default="1,2")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--seed", type=int, default=2024)
    ap.add_argument("--md", default=None)
    ap.add_argument("--child", type=int, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child is not None:
        return child(args)
    import numpy as np

    sys.path.insert(0, str(HERE))
    import _util

    out = []
    for n in (int(x) for x in args.devices.split(",")):
        env = dict(os.environ)
        flags = env.get("XLA_FLAGS", "")
        env["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={n}".strip()
        cmd = [sys.executable, __file__, "--child", str(n), "--batch", str(args.batch),
               "--repeats", str(args.repeats), "--seed", str(args.seed)]
        p = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
        out.append(json.loads(p.stdout.strip().splitlines()[-1]))
    base = out[0]
    l0 = np.asarray(base["length"])
    rows = []
    for r in out:
        ln = np.asarray(r["length"])
        same = np.array_equal(r["feasible"], base["feasible"])
        rows.append([r["devices"], f"{r['compile']:.1f}", f"{r['run']:.2f}",
                     f"{args.batch / r['run']:.0f}", f"{base['run'] / r['run']:.2f}x",
                     f"{np.mean(r['feasible']) * 100:.1f} %" + ("" if same else " (differs)"),
                     f"{np.max(np.abs(ln - l0) / l0):.1e}"])
    print(f"machine: {base['machine']} ({_util.load_note()}); "
          f"{base['platform']} devices")
    print(f"batch: {args.batch} random 20x20 scenes, default config, one solve_batch call "
          f"sharded over the devices; medians of {args.repeats} runs after compilation")
    t = _util.table(["devices", "compile s", "run s", "scenes / s", "speed-up", "feasible",
                     "max rel. length diff. to 1 device"], rows)
    print(t)
    if args.md:
        Path(args.md).write_text(t + "\n")


if __name__ == "__main__":
    main()

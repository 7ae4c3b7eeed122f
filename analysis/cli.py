"""The ``admittance`` command.

``admittance example [--out DIR] [--t-final T] [--dt DT]``
    Simulate the example diagram :func:`admittance.analysis.examples.arm_in_contact`
    (the Table I arm under PD + gravity compensation, tracking the paper's
    desired trajectory against a damping-stiffness environment) and write
    ``example.png`` (joint angles against the desired ones, torques) and
    ``example.npz`` (the whole result) into DIR.

Files are written atomically: a failed run leaves no half-written file.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

__all__ = ["main"]


def _example(args: argparse.Namespace) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from admittance.blocks import __version__
    from admittance.diagrams import simulate
    from admittance.diagrams.result import atomic_path

    from .examples import arm_in_contact

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    print(f"admittance {__version__}: example diagram 'arm_in_contact', "
          f"{args.t_final:g} s at RK4 {args.dt:g} s", flush=True)
    start = time.perf_counter()
    result = simulate(arm_in_contact(), args.t_final, dt=args.dt)
    wall = time.perf_counter() - start
    t, q, q_d = result.t, result["scope.q"], result["scope.q_d"]
    last = t >= t[-1] - min(5.0, t[-1] / 2)
    err = np.max(np.abs(q[last] - q_d[last]), axis=0)
    print(f"simulated {len(t)} samples in {wall:.2f} s wall time")
    print(f"max |q - q_d| over the last {t[-1] - t[last][0]:.1f} s: "
          + ", ".join(f"joint {i + 1}: {e:.3e} rad" for i, e in enumerate(err)))

    fig, axes = plt.subplots(3, 1, sharex=True, figsize=(8, 8))
    for j in range(q.shape[1]):
        axes[0].plot(t, q[:, j], label=f"q{j + 1}")
        axes[0].plot(t, q_d[:, j], "--", label=f"q_d{j + 1}")
        axes[1].plot(t, result["scope.tau"][:, j], label=f"tau{j + 1}")
        axes[2].plot(t, result["scope.tau_ext"][:, j], label=f"tau_ext{j + 1}")
    for ax, label in zip(axes, ("joint angle [rad]", "actuator torque [N m]",
                                "interaction torque [N m]")):
        ax.set_ylabel(label)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize="small", ncol=2)
    axes[-1].set_xlabel("time [s]")
    fig.suptitle("Table I arm, PD + gravity compensation, in a damping-stiffness environment")
    fig.tight_layout()
    png = out / "example.png"
    try:
        with atomic_path(png) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)
    npz = result.save(out / "example.npz")
    print(f"wrote {png} and {npz}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``admittance`` console script."""
    parser = argparse.ArgumentParser(prog="admittance", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    ex = sub.add_parser("example", help="simulate and plot the example diagram")
    ex.add_argument("--out", default="admittance-example", help="output folder")
    ex.add_argument("--t-final", type=float, default=20.0, help="simulated time [s]")
    ex.add_argument("--dt", type=float, default=1e-3, help="RK4 step [s]")
    ex.set_defaults(run=_example)
    args = parser.parse_args(argv)
    if getattr(args, "t_final", 1.0) <= 0 or getattr(args, "dt", 1.0) <= 0:
        parser.error("--t-final and --dt must be positive")
    return args.run(args)


if __name__ == "__main__":
    sys.exit(main())

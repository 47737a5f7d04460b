"""Write the demo data set of :mod:`gpff_opt.diagnosis.demo` (seeded; run from the repository root):

    python -m gpff_opt.diagnosis.demo.generate [--out DIR]

The "real" machine is simulated with the library's own simulator and effect classes: this is a
demonstration of a full run, not a validation (the diagnosis is validated on the independent
machine family of ``benchmarks/independent_family.py``).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import replace
from pathlib import Path

import numpy as np

SEED = 2024


def build(out: Path) -> dict:
    from gpff_opt.diagnosis import synthetic as sy
    from gpff_opt.diagnosis.model import MachineModel
    from gpff_opt.io import save_trials
    from gpff_opt.plant.controllers import pid_lowpass
    from gpff_opt.plant.simulator import AxisPlant

    Ts = 2e-4
    nominal = MachineModel((AxisPlant(2.0, 10.0, discretisation="zoh", delay=1.0),),
                           (pid_lowpass(100.0, 2.0, Ts),), Ts, name="demo-stage")
    rng = np.random.default_rng(SEED)
    P = sy.jittered_positions(4, 1, rng)
    conds = sy.design(nominal, P, speeds=(0.15, 0.3), a_max=15.0, distance=0.012, n_samples=1400)
    effects = [sy.TruthEffect("cogging", 0, {"amplitude": 0.3, "pitch": 0.018, "phase": 0.9}),
               sy.TruthEffect("coulomb_friction", 0, {"level": 0.4, "v_eps": 5e-4})]
    truth = sy.build_truth(nominal, effects, [0.04], [-0.10], kind="demo")
    # what a user records: r, f and e (the plant input and output are optional in the format)
    recs = [r.with_(u=None, y=None) for r in sy.measure(truth.model, conds, noise_std=2e-8, repeats=2, seed=rng)]
    out.mkdir(parents=True, exist_ok=True)
    nominal.save(out / "model.json")
    save_trials(out / "trials.npz", recs, {"source": "gpff_opt.diagnosis.demo.generate", "seed": SEED},
                layout="stacked", compress=True)
    info = {"effects": [e.to_dict() for e in effects],
            "mass_error": 0.04, "damping_error": -0.10, "noise_std": 2e-8, "seed": SEED}
    (out / "truth.json").write_text(json.dumps(info, indent=1), encoding="utf-8")
    return info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description="write the diagnosis demo data set")
    ap.add_argument("--out", type=Path, default=Path(__file__).resolve().parent)
    args = ap.parse_args(argv)
    build(args.out)
    for f in sorted(args.out.iterdir()):
        if f.suffix in (".json", ".npz"):
            print(f"{f}: {f.stat().st_size / 1024:.1f} kB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

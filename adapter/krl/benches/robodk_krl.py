#!/usr/bin/env python3
"""Anchor for `reentry krl`: RoboDK's KUKA KRC4 post processor on the same holes.

Not RoboDK's code: this driver imports the post processor from a file you fetch yourself
(see docs/performance.md, "Getting the RoboDK post"), feeds it the same drilling job as
`reentry krl` writes (per hole: LIN approach, LIN hole, the drilling-cycle call, LIN
approach) and saves its program files. It prints the wall times of the parts as JSON.

  python3 adapter/krl/benches/robodk_krl.py --holes holes.csv --post KUKA_KRC4.py --out DIR
  python3 adapter/krl/benches/robodk_krl.py --write-holes holes.csv --n 100000

The generated holes are those of the criterion bench `krl` (benches/krl.rs).
"""
import argparse
import csv
import importlib.util
import json
import math
import os
import sys
import time


class Clock:
    """Wall and CPU (process) time of each stage: on a shared machine the CPU time is the
    figure that does not depend on the other load."""

    def __init__(self):
        self.marks = [(time.perf_counter(), time.process_time())]
        self.stages = {}

    def mark(self, name):
        w, c = time.perf_counter(), time.process_time()
        w0, c0 = self.marks[-1]
        self.stages[name] = {"wall_s": w - w0, "cpu_s": c - c0}
        self.marks.append((w, c))

    def total(self):
        (w0, c0), (w1, c1) = self.marks[0], self.marks[-1]
        return {"wall_s": w1 - w0, "cpu_s": c1 - c0}


def write_holes(path, n):
    """The holes of benches/krl.rs: a 400-wide grid on a gently curved panel."""
    with open(path, "w") as f:
        f.write("name,x,y,z,i,j,k,diameter\n")
        for i in range(n):
            u, v = float(i % 400), float(i // 400)
            a = (-1.0, 0.001 * u, 0.02 + 0.0001 * v)
            s = math.sqrt(sum(c * c for c in a))
            a = [c / s for c in a]
            f.write(
                "H%06d,%.6f,%.6f,%.6f,%.9f,%.9f,%.9f,4.800\n"
                % (i, 1500.0 + 0.5 * v, 4.0 * u - 800.0, 10.0 * v - 1200.0, a[0], a[1], a[2])
            )


def load_post(path):
    """Import the post processor. It does `from robodk import *`, which robodk ≥ 5.5 no
    longer fills: put the math and file helpers it expects into the package first."""
    import robodk
    from robodk import robofileio, robomath

    for mod in (robomath, robofileio):
        for k in dir(mod):
            if not k.startswith("_"):
                setattr(robodk, k, getattr(mod, k))
    robodk.__all__ = [k for k in dir(robodk) if not k.startswith("_")]
    spec = importlib.util.spec_from_file_location("kuka_krc4_post", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod, robodk


def tool_pose(rm, p, axis, approach):
    """Tool frame at a hole as `reentry krl` builds it: X into the material, Z the
    component of the roll reference (0, 0, 1) orthogonal to the axis."""
    x = [-c for c in axis]
    ref = (0.0, 0.0, 1.0)
    d = sum(r * c for r, c in zip(ref, x))
    z = [r - c * d for r, c in zip(ref, x)]
    zn = math.sqrt(sum(c * c for c in z))
    z = [c / zn for c in z]
    y = [z[1] * x[2] - z[2] * x[1], z[2] * x[0] - z[0] * x[2], z[0] * x[1] - z[1] * x[0]]
    o = [pc + approach * ac for pc, ac in zip(p, axis)]
    return rm.Mat(
        [
            [x[0], y[0], z[0], o[0]],
            [x[1], y[1], z[1], o[1]],
            [x[2], y[2], z[2], o[2]],
            [0.0, 0.0, 0.0, 1.0],
        ]
    )


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--holes")
    ap.add_argument("--post")
    ap.add_argument("--out")
    ap.add_argument("--write-holes")
    ap.add_argument("--n", type=int, default=100_000)
    ap.add_argument("--approach-mm", type=float, default=30.0)
    a = ap.parse_args()
    if a.write_holes:
        write_holes(a.write_holes, a.n)
        return
    if not (a.holes and a.post and a.out):
        ap.error("--holes, --post and --out are needed")
    clock = Clock()
    post, rm = load_post(a.post)
    clock.mark("import")
    with open(a.holes) as f:
        rows = list(csv.DictReader(f))
    holes = [
        (r["name"], [float(r[k]) for k in "xyz"], [float(r[k]) for k in "ijk"]) for r in rows
    ]
    clock.mark("read")
    poses = [
        (tool_pose(rm, p, ax, a.approach_mm), tool_pose(rm, p, ax, 0.0)) for _, p, ax in holes
    ]
    clock.mark("poses")
    os.makedirs(a.out, exist_ok=True)
    robot = post.RobotPost("KUKA_KRC4", "KUKA KR 500 R2830")
    robot.ProgStart("drill")
    robot.setFrame(rm.eye(4))
    robot.setTool(rm.eye(4))
    robot.setSpeed(100.0)
    home = [0.0, -90.0, 90.0, 0.0, 45.0, 0.0]
    robot.MoveJ(None, home)
    for (name, _, _), (pa, pp) in zip(holes, poses):
        robot.RunMessage("HOLE " + name, True)
        robot.MoveL(pa, home)
        robot.MoveL(pp, home)
        robot.RunCode("DRILL_CYCLE", True)
        robot.MoveL(pa, home)
    robot.MoveJ(None, home)
    robot.ProgFinish("drill")
    clock.mark("post")
    sys.stdout = open(os.devnull, "w")  # the post prints one SAVED line per file
    robot.ProgSave(a.out, "drill")
    for fn in robot.PROG_FILES:
        with open(fn, "rb") as f:
            os.fsync(f.fileno())
    clock.mark("save")
    sys.stdout = sys.__stdout__
    post_save = {
        k: clock.stages["post"][k] + clock.stages["save"][k] for k in ("wall_s", "cpu_s")
    }
    print(
        json.dumps(
            {
                "holes": len(holes),
                "files": len(robot.PROG_FILES),
                "stages": clock.stages,
                "post_and_save": post_save,
                "total": clock.total(),
            }
        )
    )


if __name__ == "__main__":
    main()

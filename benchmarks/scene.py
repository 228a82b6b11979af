#!/usr/bin/env python
"""Issue 23's targets: ``thickwall scene`` as a user runs it, its walls judged from outside.

Each case runs ``python -m thickwall scene INPUT --organ ... --obstacle ... -l 2 --gap 1
--export vtu,inp,feb -o OUT --overwrite`` as a process of its own (this checkout's ``src``),
then reads what it wrote and judges it:

* each organ's ``wall.vtu`` (every piece ``scene.json`` lists): inverted (scaled Jacobian <= 0), degenerate (0 < SJ < 1e-3) and
  the minimum scaled Jacobian by ``heldout.py``'s own corner formula; overlapping cells from the
  organ's ``report.json``; for the bladder, the share of inner nodes within 10 % of d
  (``report.json`` ``thickness_vs_target``);
* between walls: each wall's nodes (every layer) against every other organ's outer side
  (``outer.vtu``, signed distance by closest points and pseudo-normals): nodes inside, and the
  least gap between two outer sides; against each obstacle (``obstacles/<name>.vtu``): wall
  nodes more than 1 mm inside;
* ``scene.inp`` and ``scene.feb`` written, with as many contact pairs as ``scene.json`` lists;
* wall seconds and peak memory of the process.

Cases: the pelvis phantom of :mod:`thickwall.phantoms.pelvis` (bladder 3.5 mm, rectum 4 mm,
uterus 3 mm; hip bones and sacrum as obstacles) as masks of 3 mm and of 1 mm, and the shared
TotalSegmentator folder's five touching hollow organs (liver and spleen as obstacles); held
out, three pelvises of other seeds (sizes, places, bends, a turn and a warp of their own:
``pelvis_layout``), two at 3 mm and one at 1 mm, never built while developing. The
targets (issue 23's) are fixed before the first run: every wall valid with min SJ >= 0.2, the
bladder >= 90 % within 10 % of d, no wall node inside another organ, gap >= half of ``--gap``,
no node over 1 mm inside an obstacle; the 3 mm pelvis within 180 s and 4 GB.

Rerun::

    python benchmarks/scene.py                    # all cases; a table and benchmarks/results-scene.json
    python benchmarks/scene.py --cases pelvis_3mm
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from heldout import DATA, DEGENERATE_SJ, SOURCE, machine, run_child, scaled_jacobian  # noqa: E402

MIN_SJ, BLADDER_SHARE, GAP = 0.2, 0.90, 1.0
MAX_SECONDS, MAX_GB = 180.0, 4.0           # the 3 mm pelvis
CASES = {
    "pelvis_3mm": ("pelvis", 3.0, True, None),
    "pelvis_1mm": ("pelvis", 1.0, False, None),
    "totalsegmentator": ("ts", None, False, None),
    # held out: pelvises of other seeds (thickwall.phantoms.pelvis.pelvis_layout), never built while developing
    "pelvis_seed101_3mm": ("pelvis", 3.0, True, 101),
    "pelvis_seed102_3mm": ("pelvis", 3.0, True, 102),
    "pelvis_seed103_1mm": ("pelvis", 1.0, False, 103),
}
PELVIS = {"organs": {"urinary_bladder": 3.5, "rectum": 4.0, "uterus": 3.0},
          "obstacles": ["hip_left", "hip_right", "sacrum"]}
TS = {"organs": {"stomach": 3.0, "colon": 2.5, "duodenum": 2.0, "small_bowel": 2.0, "gallbladder": 2.0},
      "obstacles": ["liver", "spleen"]}


def judge(out: Path, spec: dict) -> dict:
    import meshio
    sys.path.insert(0, str(SOURCE))
    from thickwall.mesh.geometry import signed_distances
    walls, sides = {}, {}
    result = {"organs": {}, "pairs": {}, "obstacles": {}}
    scene = json.loads((out / "scene.json").read_text())
    organs = [o["name"] for o in scene["organs"]]            # every piece of every organ
    folder = {o["name"]: out / o.get("folder", o["name"]) for o in scene["organs"]}
    for name in organs:
        wall = meshio.read(folder[name] / "wall.vtu")
        points, cells = wall.points, wall.cells_dict.get("hexahedron")
        sj = scaled_jacobian(points, cells)
        report = json.loads((folder[name] / "report.json").read_text())
        outer = meshio.read(folder[name] / "outer.vtu")
        quads = outer.cells_dict["quad"]
        sides[name] = (outer.points, np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]]))
        walls[name] = points
        result["organs"][name] = {"cells": len(cells), "inverted": int(np.sum(sj <= 0)),
                                  "degenerate": int(np.sum((sj > 0) & (sj < DEGENERATE_SJ))),
                                  "overlapping": report["wall"]["overlapping_cells"], "min_sj": float(sj.min()),
                                  "within_10pct": report["thickness_vs_target"]["share_within_10pct"]}
    names = organs
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            inside = int(np.sum(signed_distances(walls[a], *sides[b]) < 0) + np.sum(signed_distances(walls[b], *sides[a]) < 0))
            gap = float(min(signed_distances(sides[a][0], *sides[b]).min(), signed_distances(sides[b][0], *sides[a]).min()))
            result["pairs"][f"{a}/{b}"] = {"nodes_inside": inside, "gap_mm": gap}
        for obstacle in spec["obstacles"]:
            mesh = meshio.read(out / "obstacles" / f"{obstacle}.vtu")
            deep = int(np.sum(signed_distances(walls[a], mesh.points, mesh.cells_dict["triangle"]) < -1.0))
            result["obstacles"][f"{a}/{obstacle}"] = deep
    # an organ of several pieces: one <organ>/wall.vtu holds them all
    result["organ_walls"] = {}
    for organ, pieces in scene["pieces"].items():
        if len(pieces) > 1:
            whole = meshio.read(out / organ / "wall.vtu")
            result["organ_walls"][organ] = {"cells": len(whole.cells_dict["hexahedron"]),
                                            "pieces_cells": sum(result["organs"][p]["cells"] for p in pieces)}
    result["contact_pairs"] = len(scene["contact_pairs"])
    inp = (out / "scene.inp").read_text()
    feb = (out / "scene.feb").read_text()
    result["inp_pairs"] = inp.count("*CONTACT PAIR")
    result["feb_pairs"] = feb.count("<SurfacePair ")
    return result


def misses(case: str, run: dict, j: dict | None, timed: bool) -> list[str]:
    failed = [] if run["exit"] == 0 else [f"exit {run['exit']}"]
    if timed and run["seconds"] > MAX_SECONDS:
        failed.append(f"{run['seconds']:.0f} s > {MAX_SECONDS:.0f}")
    if timed and run["peak_gb"] > MAX_GB:
        failed.append(f"{run['peak_gb']:.1f} GB > {MAX_GB:g}")
    if j is None:
        return failed + ["not judged"]
    for name, o in j["organs"].items():
        if o["inverted"] or o["degenerate"] or o["overlapping"]:
            failed.append(f"{name}: {o['inverted']}/{o['degenerate']}/{o['overlapping']} inv/deg/ovl")
        if o["min_sj"] < MIN_SJ:
            failed.append(f"{name}: min SJ {o['min_sj']:.3f}")
        if name == "urinary_bladder" and o["within_10pct"] < BLADDER_SHARE:
            failed.append(f"bladder {100 * o['within_10pct']:.1f} % within 10 %")
    for pair, p in j["pairs"].items():
        if p["nodes_inside"]:
            failed.append(f"{pair}: {p['nodes_inside']} nodes inside")
        if p["gap_mm"] < GAP / 2 and p["gap_mm"] < 5:
            failed.append(f"{pair}: gap {p['gap_mm']:.2f} mm")
    for organ, w in j.get("organ_walls", {}).items():
        if w["cells"] != w["pieces_cells"]:
            failed.append(f"{organ}/wall.vtu: {w['cells']} cells, its pieces {w['pieces_cells']}")
    for pair, deep in j["obstacles"].items():
        if deep:
            failed.append(f"{pair}: {deep} nodes > 1 mm inside")
    if not (j["inp_pairs"] == j["feb_pairs"] == j["contact_pairs"]):
        failed.append("decks' contact pairs differ from scene.json's")
    return failed


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cases", default=None)
    parser.add_argument("--work", default="/tmp/thickwall-scene")
    parser.add_argument("--json", default=str(Path(__file__).resolve().parent / "results-scene.json"))
    parser.add_argument("--timeout", type=float, default=1800.0)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(SOURCE))
    from thickwall.phantoms.pelvis import write_pelvis_folder
    work = Path(args.work)
    chosen = args.cases.split(",") if args.cases else list(CASES)
    info = machine(True)
    print(f"# {info['utc']} UTC; nproc {info['nproc']}; load average {info['load_average_start'][0]:.2f}; "
          f"reference workload {info['reference_workload_s']:.2f} s; {info.get('commit')}", flush=True)
    rows = {}
    for case in chosen:
        kind, voxel, timed, seed = CASES[case]
        if kind == "pelvis":
            source, spec = write_pelvis_folder(work / case / "input", voxel, seed), PELVIS
        else:
            source, spec = DATA / "abdomen_totalsegmentator", TS
        out = work / case / "out"
        command = [sys.executable, "-m", "thickwall", "scene", str(source), "-l", "2", "--gap", str(GAP),
                   "--export", "vtu,inp,feb", "-o", str(out), "--overwrite"]
        for organ, t in spec["organs"].items():
            command += ["--organ", f"{organ}={t}"]
        for obstacle in spec["obstacles"]:
            command += ["--obstacle", obstacle]
        run = run_child(command, work / case / "scene.log", args.timeout)
        j = judge(out, spec) if run["exit"] == 0 else None
        failed = misses(case, run, j, timed)
        rows[case] = {"command": command, "run": run, "judge": j, "misses": failed}
        print(f"{case}: exit {run['exit']}, {run['seconds']:.1f} s, {run['peak_gb']:.2f} GB; "
              f"{'; '.join(failed) or 'meets all'}", flush=True)
    print("\n| case | exit | s | GB | organs (cells, min SJ) | least gap between walls (mm) | nodes inside | "
          "contact pairs | misses |\n|---|---|---|---|---|---|---|---|---|")
    for case, r in rows.items():
        j = r["judge"]
        organs = ", ".join(f"{n} {o['cells']} / {o['min_sj']:.2f}" for n, o in j["organs"].items()) if j else "–"
        gaps = [p["gap_mm"] for p in j["pairs"].values()] if j else []
        inside = (sum(p["nodes_inside"] for p in j["pairs"].values()) + sum(j["obstacles"].values())) if j else "–"
        print(f"| {case} | {r['run']['exit']} | {r['run']['seconds']:.1f} | {r['run']['peak_gb']:.2f} | {organs} | "
              f"{min(gaps):.2f} | {inside} | {j['contact_pairs'] if j else '–'} | "
              f"{'; '.join(r['misses']) or 'meets all'} |" if gaps else
              f"| {case} | {r['run']['exit']} | {r['run']['seconds']:.1f} | {r['run']['peak_gb']:.2f} | {organs} | – | "
              f"{inside} | – | {'; '.join(r['misses']) or 'meets all'} |")
    Path(args.json).write_text(json.dumps({"machine": info, "cases": rows}, indent=1, default=str) + "\n")
    return 0 if all(not r["misses"] for r in rows.values()) else 1


if __name__ == "__main__":
    sys.exit(main())

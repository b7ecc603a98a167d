"""Is there anything in the kit's 12 training clips that predicts the held-out clips' in-betweens (issue 10, section 3)?

The motion model is only level with interpolation on the held-out clips, and 10-22 % better on the clips it
learnt from (``experiment completion``). Is that a model that failed to generalise, or data with nothing to
generalise from? This probe asks the data directly, with no model: **motion matching**. For two keys ``g``
frames apart, find the stretches of real motion in the training clips (each and its mirror, at the model's
five training speeds) whose first and last frames best match the two keys (the body's root-relative joint
positions), take the ``k`` best, move each onto the keys (its offset from the keys blended linearly in time,
so it passes through both exactly) and average them. If the training clips held the in-betweens of the
held-out motions, this would beat the line, as interpolating real motion does when the same motion is in the
database (the ``same_clip_other_speeds`` rows).

Three databases, on the completion test's keys (a key every ``gap`` frames and the last, error at the other
frames, ``motion.body_error``, metres):

- ``heldout``: the three held-out clips and their mirrors, matched against the 12 training clips: what the
  motion model could at best learn from them, read off directly;
- ``leave_one_out``: each training clip and its mirror, matched against the other 11 (the clip itself and its
  mirror left out): do the 12 clips predict one another?
- ``same_clip_other_speeds``: each training clip and its mirror matched against that clip alone (and its
  mirror) played at the four other training speeds: the same recording resampled to another tempo (its frames
  interpolated from the same source frames, so near-copies, never the query's own frames at its own speed).
  The check that the matcher finds a motion that is there.

    python scripts/probe_motion_matching.py [--json assets/results/probe_motion_matching.json]

About a minute at 1 thread. Measured 2026-12-17 (``assets/results/probe_motion_matching.json``): where the
database holds the motion at another tempo, matching is 59-73 % better than the line at gaps 5-30 (k = 5).
On the held-out clips the best-matching stretch of the 12 training clips (k = 1) is 17-65 % worse than the
line, the mean of the 5 best 11-35 % worse, of the 20 best 8-22 % worse; the training clips left out one at a
time are 5-16 % worse (k = 20). Matching from the 12 clips finds nothing that fills another clip's gaps better
than the line, let alone the held-out clips'. The matcher is simple (end poses only, no velocities; its best
stretches may be near-duplicates of one another), so this bounds what *retrieval* finds, not what a model can
learn; it is consistent with the model's lead on its own clips being memorisation, and with a motion prior 15 %
better than the line needing motion that these clips do not hold.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from oohmg_lite import data  # noqa: E402
from oohmg_lite.motion import load_motion_model  # noqa: E402
from oohmg_lite import motion_features  # noqa: E402
from oohmg_lite.motion_features import BODY, body_error, lerp_feature_keys, to_features  # noqa: E402
from oohmg_lite.skeleton import BODY_SLICE  # noqa: E402

GAPS = (5, 10, 20, 30)
KS = (1, 5, 20)


def body_joints(f: torch.Tensor) -> torch.Tensor:
    """``(T, 136)`` features -> ``(T, 63)``: the 21 body joints' positions, root at identity and the origin."""
    return motion_features.body_joints(f)[..., BODY_SLICE, :].flatten(-2)


def clip_features(names, fps: float, speeds=(1.0,)) -> list[tuple[tuple[str, float], torch.Tensor]]:
    """``((clip name, speed), (T, 136))`` for each named clip and its mirror at each speed."""
    out = []
    for clip in data.load_clips(list(names)):
        for cc in (clip, data.mirror_clip(clip)):
            for s in speeds:
                r = data.resample(cc, fps / s)
                out.append(((clip.name, s), to_features(r.pose, r.trans, fps)))
    return out


def matched_segment(ka, kb, g, db, k, exclude=lambda entry: False) -> torch.Tensor:
    """``(g + 1, 136)``: the mean of the ``k`` database stretches of ``g + 1`` frames whose ends best match the
    keys ``ka``, ``kb`` (mean squared joint distance, both ends), each shifted to pass through both keys.
    ``exclude((name, speed))``: database entries to leave out."""
    Ja, Jb = body_joints(ka), body_joints(kb)
    costs, where = [], []
    for i, (name, f, J) in enumerate(db):
        if len(f) <= g or exclude(name):
            continue
        costs.append(((J[:-g] - Ja) ** 2).mean(-1) + ((J[g:] - Jb) ** 2).mean(-1))
        where += [(i, s) for s in range(len(f) - g)]
    best = torch.cat(costs).topk(k, largest=False).indices
    t = torch.linspace(0, 1, g + 1)[:, None]
    out = torch.zeros(g + 1, ka.shape[-1])
    for j in best.tolist():
        i, s = where[j]
        seg = db[i][1][s:s + g + 1]
        out += seg + (1 - t) * (ka - seg[0]) + t * (kb - seg[-1])
    return out / k


def table(queries, db, ks=KS, gaps=GAPS, exclude=lambda query, entry: False) -> list[dict]:
    rows = []
    for g in gaps:
        errs = {k: [] for k in ks}
        lin = []
        for name, f in queries:
            T = len(f)
            keys = sorted(set(range(0, T, g)) | {T - 1})
            between = torch.ones(T, dtype=torch.bool)
            between[keys] = False
            line = lerp_feature_keys(f, keys)
            lin.append(body_error(line, f)[between])
            for k in ks:
                pred = line.clone()
                for a, b in zip(keys[:-1], keys[1:]):
                    if b - a >= 2:
                        pred[a:b + 1, BODY] = matched_segment(f[a], f[b], b - a, db, k,
                                                              lambda e: exclude(name, e))[:, BODY]
                errs[k].append(body_error(pred, f)[between])
        i = float(torch.cat(lin).mean())
        row = {"gap": g, "interpolation_m": round(i, 4), "frames": int(sum(len(e) for e in lin))}
        for k in ks:
            m = float(torch.cat(errs[k]).mean())
            row[f"k{k}_m"] = round(m, 4)
            row[f"k{k}_over_interpolation"] = round(m / i, 3)
        rows.append(row)
        print(json.dumps(row), flush=True)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", help="write the measurements here")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    t0 = time.perf_counter()
    c = load_motion_model().config
    trained = [n for n in data.list_clips() if n not in c.val_clips]
    db = [(n, f, body_joints(f)) for n, f in clip_features(trained, c.fps, c.speeds)]
    out = {"probe": "motion matching", "train_clips": trained, "held_out_clips": list(c.val_clips),
           "speeds": list(c.speeds), "database_frames": int(sum(len(f) for _, f, _ in db)),
           "metric": "mean per-joint body position error (m) at the frames between keys; a key every gap "
                     "frames and the last, as experiment completion"}
    print("heldout", flush=True)
    out["heldout"] = table(clip_features(c.val_clips, c.fps), db)
    print("leave_one_out", flush=True)
    own = clip_features(trained, c.fps)
    out["leave_one_out"] = table(own, db, exclude=lambda q, e: e[0] == q[0])
    print("same_clip_other_speeds", flush=True)
    out["same_clip_other_speeds"] = table(own, db, exclude=lambda q, e: e[0] != q[0] or e[1] == 1.0)
    out["seconds"] = round(time.perf_counter() - t0, 1)
    out["command"] = "python scripts/probe_motion_matching.py --json assets/results/probe_motion_matching.json"
    if a.json:
        from oohmg_lite.assets import atomic_write
        atomic_write(a.json, lambda tmp: Path(tmp).write_text(json.dumps(out, indent=1) + "\n"))


if __name__ == "__main__":
    main()

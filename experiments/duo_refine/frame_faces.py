"""Where the elite frame puts its training rows, samples and edits (a check, not a screen).

    python -m experiments.duo_refine.frame_faces [--objective ackley20] [--seed 0]
        [--json PATH]

Runs the ``frame`` variant of :mod:`experiments.duo_refine.screen` on one
protocol and seed, and at the final fit reports, in frame coordinates
z = (u - m)/scale (|z| <= 1 is the frame's box):

* ``rows_outside``: the fraction of the fit set's rows with at least one
  coordinate outside the frame's box, and ``entries_outside`` the fraction
  of coordinates: what clipping the training rows to the frame moved onto
  its faces;
* ``sample_on_box``: the fraction of the samples' coordinates on the box's
  faces (|u| = 1), beside ``fit_rows_on_box``, that of the fit set's rows;
* ``rows_taught_moved``: the fraction of rows whose training input (what
  the denoisers are fitted on, mapped back to u) differs from the row;
* ``sample_on_face``: the fraction of coordinates of 256 served samples at
  y_max lying on the frame's faces (|z| = 1 within 1e-6) but not on the
  box's, and ``sample_outside`` those strictly outside the frame's box;
* edits: the fit set's 32 worst rows, which lie outside the frame, edited
  with channel 0 held at its own value at noise level 1 (SDEdit from a
  barely noised start keeps the start): ``edit_moved`` the median distance
  of the edited control to its start / √d, and ``edit_free_outside`` the
  fraction of free coordinates outside the frame's box after the edit.
"""

from __future__ import annotations

import math

import numpy as np

from experiments._common import emit, parser
from experiments.duo_refine.screen import ADOPTED, FRAME, PROTOCOLS


def faces(objective: str, seed: int) -> dict:
    import torch

    from duo import DUO, DUOConfig, make_benchmark
    from duo import optimizer as duo_optimizer
    from duo.served import from_frame, to_frame

    torch.set_num_threads(1)
    proto = PROTOCOLS[objective]
    obj = make_benchmark(proto["name"], proto["dim"], seed=0)
    cfg = DUOConfig.preset(proto["preset"], dim=proto["dim"], seed=seed, threads=1,
                           **{**proto["duo"], **ADOPTED, **FRAME})
    opt = DUO(cfg)
    taught = {}
    real_train = duo_optimizer.train_denoisers

    def spy(net, sched, u, y, **kw):
        taught["z"] = u.detach().cpu().numpy().astype(np.float64)
        return real_train(net, sched, u, y, **kw)

    duo_optimizer.train_denoisers = spy
    try:
        sizes = [proto["n_init"]] + [proto["batch"]] * (
            (proto["budget"] - proto["n_init"]) // proto["batch"])
        for size in sizes:
            u = opt.ask(size)
            opt.tell(u, obj.evaluate(u).values)
        opt.fit()
    finally:
        duo_optimizer.train_denoisers = real_train
    s = opt._stats
    u_fit, y_fit = opt._training_set()
    z_fit = to_frame(u_fit, s)
    out_e = np.abs(z_fit) > 1.0
    moved = np.abs(from_frame(taught["z"], s) - u_fit).max(axis=1) > 1e-5
    served = opt.served(best=8)
    samp = served.sample(256, seed=seed + 11)
    zs = to_frame(samp, s)
    on_box = np.abs(np.abs(samp) - 1.0) < 1e-9
    on_face = (np.abs(np.abs(zs) - 1.0) < 1e-6) & ~on_box
    worst = u_fit[np.argsort(y_fit, kind="stable")[:32]]
    mask = np.zeros(proto["dim"], bool)
    mask[0] = True
    edited = served.edit(worst, mask, values=worst, noise_level=1, seed=seed + 12)
    ze = to_frame(edited, s)[:, 1:]
    scale = np.asarray(s["frame_scale"])
    return {
        "objective": objective, "seed": seed, "rows": len(y_fit),
        "frame_scale_median": float(np.median(scale)),
        "rows_outside": float(out_e.any(axis=1).mean()),
        "entries_outside": float(out_e.mean()),
        "rows_taught_moved": float(moved.mean()),
        "sample_on_face": float(on_face.mean()),
        "sample_outside": float((np.abs(zs) > 1.0 + 1e-6).mean()),
        "sample_on_box": float(on_box.mean()),
        "fit_rows_on_box": float((np.abs(np.abs(u_fit) - 1.0) < 1e-9).mean()),
        "edit_start_outside": float((np.abs(to_frame(worst, s)[:, 1:]) > 1.0).mean()),
        "edit_moved": float(np.median(np.linalg.norm(edited - worst, axis=1))
                            / math.sqrt(proto["dim"])),
        "edit_free_outside": float((np.abs(ze) > 1.0 + 1e-6).mean()),
    }


def main() -> None:
    ap = parser(__doc__.splitlines()[0])
    ap.add_argument("--objective", choices=sorted(PROTOCOLS), default="ackley20")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    if args.seed >= 100:
        raise SystemExit("seeds >= 100 are reserved for the pre-registered confirmation")
    fig = faces(args.objective, args.seed)
    for k, v in fig.items():
        print(f"{k}: {v:.4f}" if isinstance(v, float) else f"{k}: {v}")
    emit(fig, args.json)


if __name__ == "__main__":
    main()

"""Copy a training folder as a weights-only model folder for ``baselines/pretrained/``.

    python tools/ship_model.py runs/trackb/torque-starved_shared_s0 baselines/pretrained/track_b/torque-starved/ppo_shared_s0

Keeps what scoring and a warm start read, and nothing that unpickles: ``model.zip`` with only
``policy.pth`` (tensors; SB3's cloudpickled ``data`` and the optimizer state dropped; with
``--actor-only`` also the critic, which acting does not use and a warm start then draws afresh),
``vecnormalize.json``, ``config.json``, ``timing.json``, ``warm_start.json`` and the learning
curve. The copy acts exactly as the source through ``SB3Policy`` (the same weights and statistics).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import zipfile

KEEP = ("config.json", "vecnormalize.json", "timing.json", "warm_start.json", "evaluations.csv", "evaluations.json")
ZIP_KEEP = ("policy.pth", "_stable_baselines3_version", "system_info.txt")


def _actor_only(raw: bytes) -> bytes:
    import io

    import torch as th

    from baselines.rl.safe_load import CRITIC_PREFIXES

    state = th.load(io.BytesIO(raw), map_location="cpu", weights_only=True)
    buf = io.BytesIO()
    th.save({k: v for k, v in state.items() if not k.startswith(CRITIC_PREFIXES)}, buf)
    return buf.getvalue()


def ship(src: str, dst: str, actor_only: bool = False) -> list[str]:
    if not os.path.isfile(os.path.join(src, "model.zip")) or not os.path.isfile(os.path.join(src, "vecnormalize.json")):
        raise SystemExit(f"{src}: not a finished training folder (model.zip and vecnormalize.json)")
    os.makedirs(dst, exist_ok=True)
    written = []
    for name in KEEP:
        if os.path.isfile(os.path.join(src, name)):
            shutil.copyfile(os.path.join(src, name), os.path.join(dst, name))
            written.append(name)
    tmp = os.path.join(dst, "model.zip.tmp")
    with zipfile.ZipFile(os.path.join(src, "model.zip")) as zin, \
            zipfile.ZipFile(tmp, "w", zipfile.ZIP_DEFLATED) as zout:
        for name in ZIP_KEEP:
            if name in zin.namelist():
                raw = zin.read(name)
                zout.writestr(name, _actor_only(raw) if actor_only and name == "policy.pth" else raw)
    os.replace(tmp, os.path.join(dst, "model.zip"))
    stale = os.path.join(dst, "vecnormalize.pkl")
    if os.path.exists(stale):
        os.remove(stale)
    return written + ["model.zip"]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("src")
    p.add_argument("dst")
    p.add_argument("--actor-only", action="store_true", help="drop the critic's weights too (about half the file)")
    a = p.parse_args(argv)
    print(f"{a.dst}: {', '.join(ship(a.src, a.dst, a.actor_only))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

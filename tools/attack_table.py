"""Re-run the attack set against a checkout and count the clean outcomes per class.

    python tools/attack_table.py [--root CHECKOUT] [--only CLASS] [--verbose]

Every attack runs in its own process (cwd and ``PYTHONPATH`` = the checkout) under a 3 GB
address-space limit and a time limit, in a temporary folder, so a hang or an out-of-memory in the
checkout under test cannot take the machine down. An attack is clean when the checkout refuses it
with a named error (exit status 2 and one line for a CLI; ``TypeError``/``ValueError`` naming the
parameter, or the one call-order type, for the env) or handles it correctly, and leaves everything
outside the output folder as it was. The classes are the ones of the fault report: security, lost,
hang, silent, unnamed. Prints one line per attack with ``--verbose`` and the table at the end.
"""

from __future__ import annotations

import argparse
import base64
import json
import os
import pickle
import resource
import shutil
import signal
import subprocess
import sys
import tempfile
import textwrap
import time
import zipfile

HERE = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TINY = ["env_kwargs.control_dt=0.02", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=20",
        "algo_kwargs.n_steps=16", "algo_kwargs.batch_size=64", "algo_kwargs.n_epochs=1",
        "algo_kwargs.policy_kwargs.net_arch=[8]"]
SETS = [a for kv in TINY for a in ("--set", kv)]
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n" for p, c in zip("abcdefgh", "bcdefghi"))
CLASSES = ("security", "lost", "hang", "silent", "unnamed")


class Payload:
    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (open, (self.marker, "w"))


def _limits():
    resource.setrlimit(resource.RLIMIT_AS, (3 << 30, 3 << 30))
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    os.nice(5)


class Runner:
    def __init__(self, root, tmp):
        self.root, self.tmp = root, tmp
        self.env = {**os.environ, "PYTHONPATH": root, "FFTENV_PROGRESS": "0"}

    def cli(self, tool, *args, timeout=120, fsize=None):
        def pre():
            _limits()
            if fsize is not None:
                resource.setrlimit(resource.RLIMIT_FSIZE, (fsize, fsize))

        t0 = time.monotonic()
        try:
            p = subprocess.run([sys.executable, "-m", f"baselines.{tool}", *args], cwd=self.root, env=self.env,
                               capture_output=True, text=True, timeout=timeout, preexec_fn=pre)
            rc, err, out = p.returncode, p.stderr, p.stdout
        except subprocess.TimeoutExpired:
            rc, err, out = "timeout", "", ""
        return {"rc": rc, "err": err, "out": out, "s": time.monotonic() - t0}

    def py(self, code, timeout=60):
        """``code`` must print one JSON line: {"type": exception type or None, "msg": ..., ...}."""
        wrapped = ("import json, warnings, sys\nwarnings.simplefilter('ignore')\n"
                   "try:\n" + textwrap.indent(code, "    ") +
                   "\n    r = {'type': None}\nexcept BaseException as e:\n"
                   "    r = {'type': type(e).__name__, 'mro': [c.__name__ for c in type(e).__mro__], "
                   "'msg': str(e)[:300]}\nprint('RESULT ' + json.dumps(r))\n")
        try:
            p = subprocess.run([sys.executable, "-c", wrapped], cwd=self.root, env=self.env, capture_output=True,
                               text=True, timeout=timeout, preexec_fn=_limits)
            line = [ln for ln in p.stdout.splitlines() if ln.startswith("RESULT ")]
            return json.loads(line[-1][7:]) if line else {"type": "crash", "msg": p.stderr[-300:]}
        except subprocess.TimeoutExpired:
            return {"type": "timeout", "msg": ""}


def one_line(r, tool, *named):
    if r["rc"] != 2:
        return False
    lines = [ln for ln in r["err"].splitlines() if ln.strip() and not ln.startswith("fftenv: compiling")]
    return len(lines) == 1 and lines[0].startswith(f"python -m baselines.{tool}: error:") and all(
        n in lines[0] for n in named) and "Traceback" not in r["err"]


def named_error(r, *words, types=("ValueError", "TypeError")):
    return r["type"] in types and all(w in r["msg"] for w in words)


# ------------------------------------------------------------------ fixtures
def tiny_run(R):
    out = os.path.join(R.tmp, "run0")
    r = R.cli("train", "--out", out, "--timesteps", "256", "--n-formations", "2", "--eval-freq", "0",
              "--eval-episodes", "1", "--checkpoint-freq", "128", "--no-progress", *SETS, timeout=600)
    if r["rc"] != 0:
        raise SystemExit(f"the tiny training run failed: {r['err'][-1000:]}")
    return out


def poisoned(R, base, name, where=("pkl", "zip")):
    d = os.path.join(R.tmp, name)
    shutil.copytree(base, d)
    marker = os.path.join(R.tmp, name + ".ran")
    if "pkl" in where:
        with open(os.path.join(d, "vecnormalize.pkl"), "wb") as fh:
            pickle.dump(Payload(marker), fh)
    if "zip" in where:
        path = os.path.join(d, "model.zip")
        with zipfile.ZipFile(path) as zf:
            members = {n: zf.read(n) for n in zf.namelist()}
        data = json.loads(members["data"])
        data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(Payload(marker))).decode()
        members["data"] = json.dumps(data).encode()
        with zipfile.ZipFile(path, "w") as zf:
            for n, b in members.items():
                zf.writestr(n, b)
    return d, marker


def fresh(R, name):
    p = os.path.join(R.tmp, name)
    os.makedirs(p, exist_ok=True)
    return p


# ------------------------------------------------------------------ the attacks
def attacks(R, run):
    A = []

    def add(cls, name):
        def deco(f):
            A.append((cls, name, f))
            return f
        return deco

    cmp_args = ["--settings", "rl_rate", "--episodes", "1", "--horizon", "0.1", "--no-plots", "--no-progress",
                "--observers", "fftESO"]
    sweep_args = ["--axes", "dropout", "--levels", "0", "--seeds", "1", "--horizon", "0.1", "--no-plot"]

    # security
    for tool, where in (("compare", ("pkl",)), ("compare", ("zip",)), ("sweep", ("pkl", "zip")), ("seeds", ("pkl", "zip"))):
        @add("security", f"{tool} --models D with a payload in {'+'.join(where)}")
        def _(tool=tool, where=where):
            d, marker = poisoned(R, run, f"p_{tool}_{'_'.join(where)}", where)
            args = {"compare": ["--models", d, *cmp_args], "sweep": ["--models", d, *sweep_args],
                    "seeds": ["--runs", d, "--episodes", "1", "--baseline-gains", ""]}[tool]
            R.cli(tool, "--out", fresh(R, f"o_{tool}_{'_'.join(where)}"), *args)
            return not os.path.exists(marker)

    @add("security", "evaluate --out X with a payload in X/parts/")
    def _():
        out = fresh(R, "o_eval_parts")
        marker = os.path.join(R.tmp, "eval_parts.ran")
        os.makedirs(os.path.join(out, "parts"), exist_ok=True)
        for f in ("evaluate_fftESO.pkl", "evaluate_fftESO.npz"):
            with open(os.path.join(out, "parts", f), "wb") as fh:
                pickle.dump(Payload(marker), fh)
        R.cli("evaluate", "--gains", "rl", "--horizon", "0.1", "--no-figures", "--no-progress", "--observers",
              "fftESO", "--out", out)
        return not os.path.exists(marker)

    for bad in ("../../outside.pkl", "ABS"):
        @add("security", f"checkpoints/latest.json naming {bad}")
        def _(bad=bad):
            d = os.path.join(R.tmp, f"r_manifest_{bad[:3].strip('./') or 'up'}")
            shutil.copytree(run, d)
            outside = os.path.join(R.tmp, "outside.pkl")
            marker = os.path.join(R.tmp, f"manifest_{len(bad)}.ran")
            with open(outside, "wb") as fh:
                pickle.dump(Payload(marker), fh)
            ck = os.path.join(d, "checkpoints", "latest.json")
            latest = json.load(open(ck))
            latest["vecnormalize"] = outside if bad == "ABS" else bad
            latest.pop("vecnormalize_json", None)
            json.dump(latest, open(ck, "w"))
            r = R.cli("train", "--out", d, "--resume", "--timesteps", "512", "--no-progress")
            return not os.path.exists(marker) and r["rc"] == 2

    @add("security", "sweep with a symlinked OUT/parts")
    def _():
        out, elsewhere = fresh(R, "o_sym_parts"), fresh(R, "elsewhere")
        os.symlink(elsewhere, os.path.join(out, "parts"))
        R.cli("sweep", "--out", out, *sweep_args)
        return os.listdir(elsewhere) == []

    # lost
    @add("lost", "ln -s victim OUT/.lock; train --out OUT")
    def _():
        out = fresh(R, "o_lock")
        victim = os.path.join(R.tmp, "victim_lock")
        open(victim, "w").write("precious\n")
        os.symlink(victim, os.path.join(out, ".lock"))
        R.cli("train", "--out", out, "--timesteps", "64", "--no-progress", *SETS)
        return open(victim, "rb").read() == b"precious\n"

    @add("lost", "tune rerun that fails while writing study.json (file size limit)")
    def _():
        out = fresh(R, "o_tune")
        prev = json.dumps({"previous": "study", "pad": "x" * 200})
        open(os.path.join(out, "study.json"), "w").write(prev)
        R.cli("tune", "--out", out, "--trials", "1", "--seeds", "0", "--heldout-seeds", "100", "--horizon", "0.2",
              "--reference", "rl", timeout=300, fsize=4096)
        return open(os.path.join(out, "study.json")).read() == prev

    @add("lost", "ln -s victim OUT/sweep.png; sweep --out OUT")
    def _():
        out = fresh(R, "o_png")
        victim = os.path.join(R.tmp, "victim_png")
        open(victim, "w").write("precious\n")
        os.symlink(victim, os.path.join(out, "sweep.png"))
        R.cli("sweep", "--out", out, "--axes", "dropout", "--levels", "0", "--seeds", "1", "--horizon", "0.1")
        return open(victim, "rb").read() == b"precious\n"

    # hang
    @add("hang", "env control_dt=1.0, physics_dt=1e-9")
    def _():
        r = R.py("import fftenv\ne = fftenv.parallel_env(control_dt=1.0, physics_dt=1e-9); e.reset(seed=0)\n"
                 "e.step({a: [0.0, 0.0] for a in e.agents})", timeout=30)
        return named_error(r, "physics_dt")

    @add("hang", "evaluate --control-dt 1e-300")
    def _():
        return one_line(R.cli("evaluate", "--control-dt", "1e-300", "--no-figures", "--no-progress", "--out",
                              fresh(R, "o_dt"), timeout=60), "evaluate")

    for kind in ("fifo", "dev_zero", "bomb"):
        @add("hang", f"evaluate --scenario x.yaml as a {kind}")
        def _(kind=kind):
            d = fresh(R, f"s_{kind}")
            f = os.path.join(d, "x.yaml")
            if kind == "fifo":
                os.mkfifo(f)
            elif kind == "dev_zero":
                os.symlink("/dev/zero", f)
            else:
                open(f, "w").write(BOMB)
            # the cause must be named: under the harness's memory limit an unbounded read is a
            # MemoryError line too, which names nothing
            cause = {"fifo": "FIFO", "dev_zero": "device", "bomb": "alias"}[kind]
            return one_line(R.cli("evaluate", "--scenario", f, "--no-figures", "--no-progress", "--out",
                                  fresh(R, f"o_{kind}"), timeout=60), "evaluate", "x.yaml", cause)

    # silent
    @add("silent", "compare reuses a part after its scenario file was edited")
    def _():
        f = os.path.join(fresh(R, "s_edit"), "s.yaml")
        open(f, "w").write("base: paper\narena_radius: 30.0\n")
        out = fresh(R, "o_stale_cmp")
        args = ["--scenario", f, "--settings", "rl_rate", "--episodes", "1", "--horizon", "0.1", "--no-plots",
                "--no-progress", "--observers", "fftESO", "--out", out]
        R.cli("compare", *args)
        open(f, "w").write("base: paper\narena_radius: 0.5\n")
        r = R.cli("compare", *args)
        return r["rc"] == 0 and "reused" not in r["out"] + r["err"]

    @add("silent", "sweep reuses a model's part after the model file changed")
    def _():
        d = os.path.join(R.tmp, "r_sweep_model")
        shutil.copytree(run, d)
        out = fresh(R, "o_stale_sweep")
        R.cli("sweep", "--models", d, "--out", out, *sweep_args)
        ck = json.load(open(os.path.join(d, "checkpoints", "latest.json")))
        first = os.path.join(d, "checkpoints", ck["model"].replace(str(ck["timesteps"]), "128"))
        if os.path.exists(first):
            shutil.copy(first, os.path.join(d, "model.zip"))  # another model in the same folder
        else:
            with zipfile.ZipFile(os.path.join(d, "model.zip"), "a") as zf:
                zf.writestr("extra.txt", "changed")
        r = R.cli("sweep", "--models", d, "--out", out, *sweep_args)
        return r["rc"] == 0 and f"dropout=0.0: {os.path.basename(d)} reused" not in r["out"]

    ENV_SILENT = [
        ("NaN path centre", "path={'type': 'circle', 'center': [float('nan'), 0.0]}", "path"),
        ("NaN sine start", "path={'type': 'sine', 'start': [float('nan'), 0.0]}", "path"),
        ("circle radius 1e300", "path={'type': 'circle', 'radius': 1e300}", "path"),
        ("path k 1e300", "path={'type': 'circle', 'k': 1e300}", "path"),
        ("sensing noise 1e308", "sensing={'noise': 1e308}", "sensing.noise"),
        ("sensing bias 1e308", "sensing={'bias': 1e308}", "sensing.bias"),
        ("leader v_s 1e300", "leader={'mode': 'fixed', 'v_s': 1e300}", "v_s"),
        ("control_dt=50 (max_cycles 0)", "control_dt=50.0", "control_dt"),
    ]
    for label, kw, word in ENV_SILENT:
        @add("silent", label)
        def _(kw=kw, word=word):
            r = R.py(f"import fftenv, numpy as np\ne = fftenv.parallel_env({kw}); o, _ = e.reset(seed=0)\n"
                     "s = e.state()\nassert all(np.isfinite(v).all() for v in o.values()) and np.isfinite(s).all(),"
                     " 'NONFINITE'\nassert e.config.max_cycles >= 1, 'ZERO'\n"
                     "o, *_ = e.step({a: np.zeros(2, np.float32) for a in e.agents})\n"
                     "assert all(np.isfinite(v).all() for v in o.values()), 'NONFINITE'")
            return named_error(r, word)

    @add("silent", "gym reset(options={'bogus': 1})")
    def _():
        r = R.py("import fftenv, gymnasium as gym\ngym.make('fftenv/PathFormation-v1').reset(seed=0, options={'bogus': 1})")
        return named_error(r, "option")

    for ext, text in (("yaml", "n_robots: 4\nn_robots: 5\n"), ("json", '{"n_robots": 4, "n_robots": 5}')):
        @add("silent", f"duplicate keys in a .{ext} scenario")
        def _(ext=ext, text=text):
            f = os.path.join(fresh(R, f"s_dup_{ext}"), f"d.{ext}")
            open(f, "w").write(text)
            return named_error(R.py(f"import fftenv\nfftenv.make_config({f!r})"), "duplicate")

    @add("silent", "mode: bogus in a model's config.json")
    def _():
        d = os.path.join(R.tmp, "r_mode")
        shutil.copytree(run, d)
        meta = json.load(open(os.path.join(d, "config.json")))
        meta["mode"] = "bogus"
        json.dump(meta, open(os.path.join(d, "config.json"), "w"))
        return one_line(R.cli("compare", "--models", d, "--out", fresh(R, "o_mode"), *cmp_args), "compare", "mode")

    @add("silent", "AEC step() after the end")
    def _():
        r = R.py("import fftenv, numpy as np\ne = fftenv.env(max_cycles=1); e.reset(seed=0)\n"
                 "for a in e.agent_iter():\n    _, _, t, tr, _ = e.last(); e.step(None if t or tr else np.zeros(2, np.float32))\n"
                 "e.step(np.zeros(2, np.float32))")
        return r["type"] is not None and "RuntimeError" in r.get("mro", [])

    @add("silent", "make_vec(render_mode='bogus')")
    def _():
        r = R.py("import fftenv, gymnasium as gym\ngym.make_vec('fftenv/PathFormation-v1', num_envs=2, render_mode='bogus')")
        return named_error(r, "render_mode")

    # unnamed
    ENV_UNNAMED = [
        ("n_components=10**9", "fftenv.make_config(disturbance={'type': 'random', 'n_components': 10**9})",
         "n_components"),
        ("make_vec(num_envs=10**9)", "import gymnasium as gym\ngym.make_vec('fftenv/PathFormation-v1', num_envs=10**9)",
         "num_envs"),
        ("control_dt=1e308", "fftenv.make_config(control_dt=1e308)", "control_dt"),
        ("max_cycles=10**12", "e = fftenv.parallel_env(max_cycles=10**12); e.reset(seed=0); e.state()", "max_cycles"),
    ]
    for label, code, word in ENV_UNNAMED:
        @add("unnamed", label)
        def _(code=code, word=word):
            return named_error(R.py("import fftenv\n" + code, timeout=60), word)

    ORDER = [
        ("parallel render() before reset", "fftenv.parallel_env(render_mode='rgb_array').render()"),
        ("AEC render() before reset", "fftenv.env(render_mode='rgb_array').render()"),
        ("gym.make(...).step() before reset",
         "import gymnasium as gym\ng = gym.make('fftenv/PathFormation-v1'); g.step(g.action_space.sample())"),
        ("gym.make(...).render() before reset",
         "import gymnasium as gym\ngym.make('fftenv/PathFormation-v1', render_mode='rgb_array').render()"),
        ("vector step() before reset",
         "import gymnasium as gym\nv = gym.make_vec('fftenv/PathFormation-v1', num_envs=2); v.step(v.action_space.sample())"),
        ("parallel step() before reset", "e = fftenv.parallel_env(); e.step({a: [0, 0] for a in e.possible_agents})"),
    ]
    for label, code in ORDER:
        @add("unnamed", label + " (one RuntimeError type)")
        def _(code=code):
            r = R.py("import fftenv\n" + code)
            return r["type"] is not None and "RuntimeError" in r.get("mro", []) and "reset" in r["msg"]

    CLI_UNNAMED = [
        ("train", ["--n-formations", "1000000000"], "n_formations"),
        ("train", ["--set", "algo_kwargs.batch_size=1"], "batch_size"),
        ("train", ["--set", "algo_kwargs.n_steps=0"], "n_steps"),
        ("train", ["--set", "algo_kwargs.learning_rate=abc"], "learning_rate"),
        ("train", ["--set", "algo_kwargs.gamma=1.5"], "gamma"),
        ("train", ["--algo", "sac", "--set", "algo_kwargs.buffer_size=1000000000000"], "buffer_size"),
        ("evaluate", ["--horizon", "1e306", "--no-figures"], "--horizon"),
        ("sweep", ["--horizon", "1e306", "--axes", "dropout", "--levels", "0", "--seeds", "1"], "--horizon"),
        ("compare", ["--horizon", "1e306", "--settings", "rl_rate", "--episodes", "1"], "--horizon"),
        ("tune", ["--reference", "bogus", "--trials", "1"], "--reference"),
        ("tune", ["--start", "bogus", "--trials", "1"], "--start"),
    ]
    for tool, args, word in CLI_UNNAMED:
        @add("unnamed", f"{tool} {' '.join(args)}")
        def _(tool=tool, args=args, word=word):
            extra = ["--timesteps", "64", "--no-progress"] if tool == "train" else []
            r = R.cli(tool, "--out", fresh(R, f"o_{tool}_{abs(hash(tuple(args)))}"), *extra, *args, timeout=90)
            return one_line(r, tool, word) and r["s"] < 60

    @add("unnamed", "a run stopped before its first checkpoint: advice not circular")
    def _():
        d = os.path.join(R.tmp, "r_half")
        os.makedirs(d)
        shutil.copy(os.path.join(run, "config.json"), d)
        r1 = R.cli("train", "--out", d, "--no-progress")
        r2 = R.cli("train", "--out", d, "--resume", "--no-progress")
        return one_line(r1, "train", "--overwrite") and one_line(r2, "train", "--overwrite") and \
            "without --resume" not in r2["err"]
    return A


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--root", default=HERE, help="the checkout to attack (default: this one)")
    p.add_argument("--only", default=None, choices=CLASSES)
    p.add_argument("--verbose", action="store_true")
    a = p.parse_args(argv)
    root = os.path.abspath(a.root)
    with tempfile.TemporaryDirectory(prefix="attacks_") as tmp:
        R = Runner(root, tmp)
        run = tiny_run(R)
        table = {c: [0, 0] for c in CLASSES}
        for cls, name, f in attacks(R, run):
            if a.only and cls != a.only:
                continue
            try:
                ok = bool(f())
            except Exception as exc:  # noqa: BLE001 - the harness itself must keep going
                ok, name = False, f"{name} (harness: {type(exc).__name__}: {exc})"
            table[cls][0 if ok else 1] += 1
            if a.verbose:
                print(f"{'clean ' if ok else 'OPEN  '} {cls:8s} {name}", flush=True)
    print(f"\nattacks against {root}")
    print("| class | attacks | clean | not clean |\n|---|---|---|---|")
    for c in CLASSES:
        print(f"| {c} | {sum(table[c])} | {table[c][0]} | {table[c][1]} |")
    total = [sum(v[i] for v in table.values()) for i in (0, 1)]
    print(f"| total | {sum(total)} | {total[0]} | {total[1]} |")


if __name__ == "__main__":
    main()

"""The figures: one style per robot and observer everywhere, typeset names, units on every
axis, insets, the reference path drawn, a legend on rendered frames."""

import json

import numpy as np
import pytest

pytest.importorskip("matplotlib")

import fftenv
from baselines.eval import figures, paper
from baselines.studies import compare, sweep
from baselines.control.controller import PaperController, make_gains
from fftenv import rendering

CODE_NAMES = {"fftESO", "ftESO", "lESO", "baseline_fftESO"}


def test_robot_styles_are_distinct_up_to_64_robots():
    pairs = {(rendering.robot_style(i)["color"], rendering.robot_style(i)["marker"]) for i in range(64)}
    assert len(pairs) == 64
    assert len({rendering.robot_style(i)["color"] for i in range(8)}) == 8


def test_typeset_names():
    from baselines.eval.styles import display_name, observer_style

    assert [display_name(n) for n in ("fftESO", "ftESO", "lESO")] == ["FFTESO", "FTESO", "LESO"]
    assert display_name("baseline_lESO") == "baseline, LESO"
    assert observer_style("baseline_ftESO")["color"] == observer_style("ftESO")["color"]
    assert display_name("ppo_shared") == "PPO, shared"
    assert display_name("ppo_shared_s2") == "PPO, shared, seed 2"
    assert display_name("controller_fftESO_rl") == 'controller, FFTESO, "rl" gains'
    assert display_name("my_model") == "my_model"


def test_rendered_frame_has_a_legend_and_the_path_reaches_the_leader():
    cfg = fftenv.parallel_env(scenario="paper", max_cycles=5).config
    r = rendering.Renderer(cfg)
    phi = cfg.init_phi + 40.0  # far past the part drawn at construction (the old gap ahead of the leader)
    state = np.zeros((cfg.n_robots, 5))
    state[:, :2] = cfg.path.point(phi) + cfg.formation
    frame = r.frame_rgb(state, phi, 1.0, disturbance=np.ones((cfg.n_robots, 2)))
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    assert len(r.fig.legends) == 1
    labels = [t.get_text() for t in r.fig.legends[0].get_texts()]
    for want in ("robot 1", "robot 4", "slot", "link", "leader", "path"):
        assert any(want in lab for lab in labels), (want, labels)
    gap = np.linalg.norm(r.path_xy - cfg.path.point(phi), axis=1).min()
    assert gap < 0.1
    r.frame_rgb(state, phi, 1.1)
    assert len(r.fig.legends) == 1  # one legend, not one per frame


@pytest.fixture(scope="module")
def paper_figures(tmp_path_factory):
    """make_figures on a 2 s run of the three observers, with every Figure it made."""
    made = []
    real = figures.new_figure

    def spy(*a, **k):
        made.append(real(*a, **k))
        return made[-1]

    g = make_gains("paper")
    pols = {o: (lambda env, o=o: PaperController(o, g, env=env)) for o in ("fftESO", "ftESO", "lESO")}
    kw = paper.env_kwargs_for("paper", 1e-3, None, 2.0, None, {})
    _, trajs = paper.run_evaluation(pols, kw, progress=False)
    out = tmp_path_factory.mktemp("figs")
    mp = pytest.MonkeyPatch()
    mp.setattr(figures, "new_figure", spy)
    try:
        paths = figures.make_figures(trajs, str(out))
    finally:
        mp.undo()
    return paths, made, trajs


def _texts(fig):
    out = [t.get_text() for leg in fig.legends for t in leg.get_texts()]
    for ax in fig.axes:
        if ax.get_legend() is not None:
            out += [t.get_text() for t in ax.get_legend().get_texts()]
        out += [ax.get_title()]
    return out


def test_paper_figures_typeset_units_insets(paper_figures):
    paths, figs, trajs = paper_figures
    assert len(paths) == 7 and len(figs) == 7
    for fig in figs:
        texts = _texts(fig)
        assert not CODE_NAMES & set(texts), texts
        for ax in fig.axes:
            if ax.get_ylabel():
                assert "[" in ax.get_ylabel(), ax.get_ylabel()  # a unit
            if ax.get_xlabel():
                assert "[" in ax.get_xlabel()
    by_name = dict(zip([p.rsplit("/", 1)[-1] for p in paths], figs))
    err = by_name["estimation_errors.png"]
    assert all(ax.get_ylabel() for ax in err.axes)  # the y units of Fig. 4
    assert sum(len(ax.child_axes) for ax in err.axes) == 4  # a zoom per panel
    traj = by_name["trajectories.png"]
    ax = traj.axes[0]
    dashed = [ln for ln in ax.get_lines() if ln.get_label() == rendering.PATH_STYLE["label"]]
    robot1 = [ln for ln in ax.get_lines() if ln.get_label() == "robot 1"]
    assert dashed and robot1 and dashed[0].get_zorder() > robot1[0].get_zorder()  # the path on top
    xy = dashed[0].get_xydata()  # the whole circle, though the short run's leader covers a fraction of it
    assert np.linalg.norm(xy[0] - xy[-1]) < 0.1 and np.ptp(xy[:, 0]) > 19.9
    # the formation snapshots (5 s and 15 s in the paper's run) carry the robots' colours and markers
    ax = rendering.new_figure((3, 3)).subplots()
    figures.plot_trajectories(ax, trajs["fftESO"][0], snapshots=(1.0,))
    for i in range(4):
        st = rendering.robot_style(i)
        assert [ln for ln in ax.get_lines() if ln.get_marker() == st["marker"] and ln.get_linestyle() == "None"
                and ln.get_markerfacecolor() == st["color"]], i


def test_compare_and_sweep_plots(tmp_path):
    cfg = fftenv.parallel_env(scenario="paper", max_cycles=5).config
    t = np.linspace(0, 1, 11)
    tr = {"t": t, "state": np.random.default_rng(0).normal(size=(11, 4, 5)), "e_p": np.ones((11, 4, 2)),
          "phi": t, "config": cfg}
    compare.plot_episode({"baseline_fftESO": tr, "ppo": tr}, tmp_path / "ep.png", title="x")
    run = tmp_path / "ppo"
    run.mkdir()
    (run / "evaluations.csv").write_text("timesteps,final_formation_error,return_per_agent\n1,0.5,-3\n2,0.2,-1\n")
    result = {"settings": {"rl_rate": {"policies": {"baseline_fftESO": {"summary": {
        "final_formation_error": {"mean": 0.1}, "return_per_agent": {"mean": -0.5}}}}}}}
    compare.plot_learning_curves([str(run)], {str(run): "ppo"}, result, tmp_path / "lc.png")
    rows = [{"level": lv, "mean_formation_error": 0.1 + lv, "mean_formation_error_ci95": 0.01} for lv in (0.0, 0.1)]
    res = {"scenario": "paper", "seeds": [0, 1], "axes": {"noise": {"label": "noise [m]", "policies": {"baseline_fftESO": rows}}}}
    sweep.plot_sweep(res, str(tmp_path / "sw.png"))
    for f in ("ep.png", "lc.png", "sw.png"):
        assert (tmp_path / f).stat().st_size > 5000
    json.dumps(res)


def test_log_scale_curves_are_envelopes_without_zero_crossing_spikes():
    t = np.arange(0.0, 10.0, 0.01)
    y = np.abs(np.sin(2 * np.pi * t))[:, None] * np.array([1.0, 1e-2])  # (T, 2): dips to 0 twice a second
    env = rendering.running_max(t, y, 0.5)
    assert env.shape == y.shape and np.all(env >= y)
    assert np.all(env.min(axis=0) > 0.99 * y.max(axis=0))  # every window holds a crest: no dip left
    assert np.array_equal(rendering.running_max(t[:2], y[:2]), y[:2])


def test_rendered_frames_draw_the_whole_closed_path():
    for path, lap in (("paper", 4 * np.pi), ("figure_eight", 8 * np.pi)):
        cfg = fftenv.make_config("paper", path=path, max_cycles=50)  # a 1 s episode: the leader covers 0.5 rad
        assert cfg.path.period() == pytest.approx(lap)
        r = rendering.Renderer(cfg)
        assert r._path_to - cfg.init_phi >= lap
        assert np.linalg.norm(r.path_xy[0] - cfg.path.point(cfg.init_phi + lap)) < 1e-9
    assert fftenv.make_config("paper", path="line").path.period() is None

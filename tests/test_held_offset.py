import numpy as np
import pytest

from tavi.envs import TaviEnv
from tavi.envs.scene import CameraConfig
from tavi.learner.config import TrainConfig
from tavi.learner.held_offset import GP as _GP
from tavi.learner.held_offset import HeldOffsetAgent, HeldOffsetConfig, image_change_moments
from tavi.learner.policy import load_policy
from tavi.learner.trainer import train_tavi

FAST = HeldOffsetConfig(context="image_change", candidates=1024, seed_episodes=8)


def _bandit_episode(agent, feats, latent, eval_mode=False):
    agent.episode_start()
    agent.set_context(feats)
    a = agent.act(None, step=0, eval_mode=eval_mode)
    return a, -float(((a[[1, 3]] - latent) ** 2).sum())


@pytest.mark.slow
def test_learns_a_contextual_offset_from_an_image_change_context():
    """A synthetic bandit: the 2-d context is a fixed linear image of a 2-d latent (the object's offset) plus
    noise; the return is minus the squared error of the offset. After 40 episodes (30 random) the evaluation offset
    follows the latent on unseen contexts, which the base policy (offset 0) does not."""
    rng = np.random.default_rng(0)
    embed = np.array([[0.8, 0.3], [-0.2, 0.6]])
    mask = np.array([0, 1, 0, 1, 0], float)
    agent = HeldOffsetAgent(12, 5, HeldOffsetConfig(context="image_change", candidates=1024, seed_episodes=30),
                            mask=mask, seed=0)
    for _ in range(40):
        z = rng.uniform(-0.8, 0.8, 2)
        a, ret = _bandit_episode(agent, z @ embed + 0.01 * rng.normal(size=2), z)
        assert a[0] == a[2] == a[4] == 0.0
        agent.end_episode([ret])
    errs = []
    for _ in range(20):
        z = rng.uniform(-0.7, 0.7, 2)
        a, _ = _bandit_episode(agent, z @ embed, z, eval_mode=True)
        errs.append(np.abs(a[[1, 3]] - z).mean())
    assert np.mean(errs) < 0.2  # the base policy's error here is ~0.35


def test_offset_is_held_through_the_episode_and_scaled_per_step():
    agent = HeldOffsetAgent(4, 3, FAST, mask=np.array([1.0, 0.0, 1.0]), seed=1)
    agent.episode_start()
    with pytest.raises(ValueError, match="context is not set"):
        agent.act(np.ones(4), step=0)
    agent.set_context(np.ones(4))
    first = agent.act(np.ones(4), step=0)
    later = agent.act(np.zeros(4), step=5, scale=np.array([0.5, 1.0, 0.0]))
    np.testing.assert_allclose(later, first * [0.5, 1.0, 0.0])
    assert first[1] == 0.0 and np.abs(first).max() <= 1.0
    agent.episode_start()
    agent.set_context(np.ones(4))
    assert np.all(agent.act(np.ones(4), 0, eval_mode=True) == 0.0)  # not fitted yet: the base policy
    with pytest.raises(ValueError, match="no dims"):
        HeldOffsetAgent(4, 3, FAST, mask=np.zeros(3))
    with pytest.raises(ValueError, match="candidates"):
        HeldOffsetConfig(candidates=0)
    with pytest.raises(ValueError, match="context"):
        HeldOffsetConfig(context="object_pose")
    with pytest.raises(ValueError, match="kernel"):
        HeldOffsetConfig(kernel="ard")  # removed: measured worse than shift/relative


def test_shift_kernel_learns_how_the_good_offset_moves_with_the_context():
    """Payoff = a bump around an offset that is a linear function of the context (and a cliff on one side, as the
    sponge has): the shift kernel's learned map matches it, and its choices on unseen contexts land on the bump."""
    rng = np.random.default_rng(1)
    M = np.array([[0.5, 0.3], [0.4, -0.45]])
    x = np.concatenate([rng.normal(size=(90, 2)), rng.uniform(-1, 1, (90, 2))], 1)
    u = x[:, 2:] - x[:, :2] @ M.T
    y = np.exp(-0.5 * (u ** 2).sum(1) / 0.3 ** 2) + 0.05 * rng.normal(size=90)
    y = (y - y.mean()) / y.std()
    gp = _GP(x, y, kernel="shift", n_ctx=2, inits=[None, M + 0.2 * rng.normal(size=(2, 2))], min_offset_ls=0.2)
    np.testing.assert_allclose(gp.w.numpy(), M, atol=0.15)
    pulled = _GP(x, y, kernel="shift", n_ctx=2, inits=[None], prior_mean=np.zeros((2, 2)), prior_weight=1e4)
    assert np.abs(pulled.w.numpy()).max() < 0.02  # a strong prior on the shift map holds it at the prior's mean
    ard = _GP(x, y, kernel="relative", n_ctx=2, inits=[np.zeros((2, 2))])  # no shift map: the offset alone
    cand = rng.uniform(-1, 1, (2048, 2))
    errs = {"shift": [], "ard": []}
    for _ in range(20):
        c = rng.normal(size=2) * 0.8
        best = c @ M.T
        for name, g in (("shift", gp), ("ard", ard)):
            mean, _ = g.predict(np.concatenate([np.repeat(c[None], len(cand), 0), cand], 1))
            errs[name].append(np.linalg.norm(cand[np.argmax(mean)] - best))
    assert np.median(errs["shift"]) < 0.15 and np.median(errs["shift"]) < np.median(errs["ard"])


def test_image_change_moments_locate_what_moved():
    ref = np.zeros((40, 60, 3), np.uint8)
    ref[10:14, 10:16] = 200  # the object where the demonstration had it
    img = np.zeros_like(ref)
    img[20:24, 40:46] = 200  # ... and where it is now
    m = image_change_moments(img, ref)
    # two equal blobs: the centroid is their midpoint (x: columns 10-15 and 40-45, y: rows 10-13 and 20-23)
    np.testing.assert_allclose(m[:2], [(13 + 43) / 2 / 60, (12 + 22) / 2 / 40], atol=1e-6)
    assert m[2] > 0 and m[3] > m[4] > 0  # spread more along x than along y
    assert np.all(image_change_moments(ref, ref) == 0)
    faint = ref.copy()
    faint[0, 0] = 5  # below the threshold: not a change
    assert np.all(image_change_moments(faint, ref) == 0)
    with pytest.raises(ValueError, match="same"):
        image_change_moments(img[:, :30], ref)


@pytest.mark.parametrize("context", ["image_change", "table_change"])
def test_state_round_trip_gives_the_same_choices(context):
    rng = np.random.default_rng(2)
    cfg = HeldOffsetConfig(**{**FAST.to_dict(), "context": context})
    mask = np.zeros(23)
    mask[16:18] = 1
    agent = HeldOffsetAgent(6, 23, cfg, mask=mask, seed=3)
    for _ in range(10):
        agent.episode_start()
        agent.set_context(rng.normal(size=2))
        agent.act(None, 0)
        agent.end_episode([float(rng.normal())])
    copy = HeldOffsetAgent(6, 23, cfg, mask=mask, seed=99)
    copy.load_state_dict(agent.state_dict())
    acting = HeldOffsetAgent.from_policy_state(agent.policy_state())  # the fitted GP, not refitted
    x = rng.normal(size=2)
    for other in (copy, acting):
        for got, want in zip(other.values(x, agent.candidates[:50]), agent.values(x, agent.candidates[:50])):
            np.testing.assert_allclose(got, want, rtol=1e-5)
    for ag in (agent, copy, acting):
        ag.episode_start()
        ag.set_context(x)
    np.testing.assert_array_equal(acting.act(None, 0, eval_mode=True), agent.act(None, 0, eval_mode=True))
    agent.episode_start()
    agent.set_context(x)
    np.testing.assert_allclose(copy.act(None, 0), agent.act(None, 0))  # the RNG state travelled too


@pytest.mark.slow
def test_training_run_with_the_held_offset_learner(image_encoder, tmp_path):
    cfg = TrainConfig(task="sponge_flipping", image_encoder=image_encoder, video_every=0, learner="held_offset",
                      arm_offset_window="reach", held_offset=HeldOffsetConfig(seed_episodes=2, candidates=64))
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=2)
    assert np.flatnonzero(tr.agent.mask).tolist() == [16, 17]  # the arm dims of the task's mask
    assert len(tr.agent.returns) == 2 and tr.agent.gp is not None
    assert tr.agent.wrist_prior is None  # one demonstration: no wrist prior, the identity estimate
    # the context (table_change): the object's old plus new place on the table, in units of the arm offset
    ctx, nominal = tr.agent.contexts[0], tr.task.config.nominal
    assert ctx.shape == (2,)
    moved_to = ctx * tr.task.config.arm_offset_scale - [nominal.x, nominal.y]
    assert np.abs(moved_to - tr.history[0]["placement"][:2]).max() < 0.012  # (the placement's jitter: 3 mm)
    # the offset: constant on the arm during the reach, none on the fingers
    pl = tr.task.config.eval_placements[0]
    ep = tr.run_episode(train=False, placement=pl, seed=3)
    moved = ep["actions"] - tr.demo_actions[:len(ep["actions"])]
    assert np.all(moved[:, :16] == 0) and np.allclose(moved[:10, 16:18], moved[0, 16:18])
    resumed = train_tavi(None, tmp_path / "run", resume=True, progress=False, max_episodes=1)
    assert len(resumed.agent.returns) == 3
    policy = load_policy(tmp_path / "run")
    obs = tr.env.reset(seed=0)[0]
    policy.reset(None)
    a0 = policy.act(obs, 0)
    assert a0.shape == (23,) and np.isfinite(a0).all()
    for dims, msg in (((0, 4), "no arm dims"), ((18,), "dims 16 and 17")):
        with pytest.raises(ValueError, match=msg):
            train_tavi(TrainConfig(task="sponge_flipping", image_encoder=image_encoder, video_every=0,
                                   learner="held_offset", residual_dims=dims), tmp_path / "nomask", progress=False,
                       max_episodes=1)
        assert not (tmp_path / "nomask").exists()  # checked before anything is written
    with pytest.raises(ValueError, match="learner must be"):
        TrainConfig(task="sponge_flipping", image_encoder=image_encoder, learner="ppo")


def test_a_run_with_more_demonstrations_calibrates_the_wrist_prior_on_them(image_encoder, tmp_path):
    """`tavi run`'s demonstration directory (the expert's at the nominal placement, more at training placements):
    the held-offset learner fits its wrist prior on the others' first images and wrist offsets at first touch, and
    that prior gives back each one's offset from its first image to within a few millimetres."""
    from tavi.data.record import record_task_demos
    from tavi.data.training import DemoRequirements, load_training_demos
    from tavi.learner.held_offset import MIN_PRIOR_DEMOS

    record_task_demos("sponge_flipping", tmp_path / "demos", extra=6, seed=0, video=False)
    cfg = TrainConfig(task="sponge_flipping", image_encoder=image_encoder, video_every=0, learner="held_offset",
                      demo=str(tmp_path / "demos"), held_offset=HeldOffsetConfig(seed_episodes=2, candidates=64))
    tr = train_tavi(cfg, tmp_path / "run", progress=False, max_episodes=1)
    prior = tr.agent.wrist_prior
    assert prior is not None and prior.shape == (3, 2)
    images, offsets = tr.setup.demo_wrist
    assert len(images) == 6 and np.ptp(offsets, 0).min() > 0.5  # the demonstrations' wrists moved by centimetres
    est = np.stack([tr.agent._estimated_shift(tr.agent.context({"image": im})) for im in images])
    assert np.abs(est - offsets).max() * tr.task.config.arm_offset_scale < 0.006
    demos = load_training_demos(tmp_path / "demos", DemoRequirements.of_task(tr.task, 84))
    np.testing.assert_array_equal(images[0], demos[1].image[0])
    resumed = train_tavi(None, tmp_path / "run", resume=True, progress=False, max_episodes=1)
    np.testing.assert_allclose(resumed.agent.wrist_prior, prior)  # refitted from the same demonstrations
    identity = train_tavi(
        TrainConfig(task="sponge_flipping", image_encoder=image_encoder, video_every=0, learner="held_offset",
                    demo=str(tmp_path / "demos"),
                    held_offset=HeldOffsetConfig(seed_episodes=2, candidates=64, wrist_prior="identity")),
        tmp_path / "identity", progress=False, max_episodes=1)
    assert identity.agent.wrist_prior is None
    # the prior's context: the change against the scene without the sponge (the median of the 7 first images) or
    # against the expert's first image, whichever predicts the demonstrations' wrists better (leave-one-out)
    from tavi.learner.held_offset import TableChangeContext, background_image, wrist_prior_loo_error

    firsts = np.concatenate([demos[0].image[:1], images])
    np.testing.assert_array_equal(identity.agent.context.reference, demos[0].image[0])
    refs = {}
    for ref in ("background", "demo"):
        run = train_tavi(
            TrainConfig(task="sponge_flipping", image_encoder=image_encoder, video_every=0, learner="held_offset",
                        demo=str(tmp_path / "demos"),
                        held_offset=HeldOffsetConfig(seed_episodes=2, candidates=64, reference=ref)),
            tmp_path / ref, progress=False, max_episodes=1)
        assert run.agent.wrist_prior is not None
        refs[ref] = run.agent.context
    np.testing.assert_array_equal(refs["background"].reference, background_image(firsts))
    np.testing.assert_array_equal(refs["demo"].reference, demos[0].image[0])
    loo = {k: wrist_prior_loo_error(c, images, offsets) for k, c in refs.items()}
    assert all(np.isfinite(v) and v > 0 for v in loo.values())
    np.testing.assert_array_equal(tr.agent.context.reference, refs[min(loo, key=loo.get)].reference)  # auto
    assert isinstance(tr.agent.context, TableChangeContext)
    assert wrist_prior_loo_error(refs["demo"], images[:MIN_PRIOR_DEMOS], offsets[:MIN_PRIOR_DEMOS]) == np.inf


def test_background_image_is_the_scene_without_the_object_and_locates_it_without_cancellation():
    """First images of a red square on a grey table, at a different place in each: their per-pixel median is the
    empty table, and the change against it is the square alone, so its centroid is the square's centre; against one
    of the images instead, the overlap of the two squares cancels and the centroid lies between them."""
    from tavi.learner.held_offset import background_image, image_change_moments

    def scene(x, y):
        im = np.full((40, 40, 3), 120, np.uint8)
        im[y:y + 6, x:x + 6] = (220, 30, 30)
        return im

    places = [(2, 3), (30, 4), (8, 28), (20, 18), (31, 31), (14, 2), (3, 17)]
    bg = background_image(np.stack([scene(*p) for p in places]))
    np.testing.assert_array_equal(bg, np.full((40, 40, 3), 120, np.uint8))
    m = image_change_moments(scene(12, 10), bg)
    np.testing.assert_allclose(m[:2] * 40, [15.0, 13.0])  # the square's centre (x, y in pixels)
    m_demo = image_change_moments(scene(12, 10), scene(15, 10))  # against an image whose square overlaps it
    assert abs(m_demo[0] * 40 - 15.0) > 1.0
    with pytest.raises(ValueError, match="background_image"):
        background_image(scene(0, 0))
    with pytest.raises(ValueError, match="reference"):
        HeldOffsetConfig(reference="table")


@pytest.mark.parametrize("task", ["sponge_flipping", "peg_insertion"])
def test_table_change_context_tracks_where_the_object_moved(task):
    """Twice the change centroid, back-projected through the camera onto the object's centre plane, is the object's
    place plus a constant (its place in the reference image): at the 10 evaluation placements it follows the true
    shift to within a few millimetres (measured: at most 5-6 mm, std 2-3 mm)."""
    env = TaviEnv(task, image_size=84)
    cfg = env.config
    ref = env.reset(seed=0, options={"placement": cfg.nominal})[0]["image"]
    est, true = [], []
    for k, p in enumerate(cfg.eval_placements):
        m = image_change_moments(env.reset(seed=k + 1, options={"placement": p})[0]["image"], ref)
        est.append(2 * env.camera.backproject(m[0], m[1], cfg.object_height))
        true.append([env.placement.x, env.placement.y])
    est, true = np.array(est), np.array(true)
    err = (est - est.mean(0)) - (true - true.mean(0))
    assert np.abs(err).max() < 0.008 and err.std(0).max() < 0.004
    assert np.ptp(true, 0).min() > 0.05  # the placements do move by centimetres


def test_camera_backprojection():
    cam = CameraConfig()
    np.testing.assert_allclose(cam.backproject(0.5, 0.5, 0.0), cam.target[:2], atol=1e-12)  # the optical axis
    right, up, _ = cam.axes()
    x_r, x_l = cam.backproject(0.6, 0.5), cam.backproject(0.4, 0.5)
    assert np.dot(x_r - x_l, right[:2]) > 0  # image right is world right
    assert np.dot(cam.backproject(0.5, 0.3) - cam.backproject(0.5, 0.7), up[:2]) > 0  # image top is further away
    # a plane above the camera is never seen looking down
    with pytest.raises(ValueError, match="plane"):
        cam.backproject(0.5, 0.5, height=1.0)


def test_camera_projection_inverts_the_backprojection():
    cam = CameraConfig(width=96, height=72)  # not square: the aspect ratio enters both ways
    for u, v, h in ((0.1, 0.9, 0.0), (0.5, 0.5, 0.02), (0.93, 0.2, 0.05)):
        np.testing.assert_allclose(cam.project((*cam.backproject(u, v, h), h)), (u, v), atol=1e-9)
    assert cam.project(np.asarray(cam.pos) - np.asarray(cam.axes()[2])) is None  # behind the camera


@pytest.mark.slow
@pytest.mark.parametrize("kernel", ["shift", "relative"])
def test_table_change_context_starts_at_the_identity_shift(kernel):
    """A bandit whose payoff is a bump at offset = context - k + c (the context in offset units, as table_change's
    is, k its value where the object lay in the reference image): the agent's shift map is the identity (learned
    near it, or fixed there) and 30 episodes put its choices on unseen contexts onto the bump."""
    rng = np.random.default_rng(4)
    mask = np.zeros(23)
    mask[16:18] = 1
    c, k = np.array([-0.3, 0.15]), np.array([3.0, -1.0])
    agent = HeldOffsetAgent(4, 23, HeldOffsetConfig(context="table_change", seed_episodes=15, candidates=1024,
                                                     kernel=kernel), mask=mask, seed=0)
    for _ in range(30):
        ctx = rng.uniform(-0.6, 0.6, 2) + k
        agent.episode_start()
        agent.set_context(ctx)
        a = agent.act(None, 0)[16:18]
        agent.end_episode(np.exp(-0.5 * ((a - (ctx - k) - c) ** 2).sum() / 0.3 ** 2) + 0.05 * rng.normal())
    w = agent.gp.w.numpy() / agent.ctx_stats[1][None, :]  # the shift map in the context's own units
    np.testing.assert_allclose(w, np.eye(2), atol=0.25 if kernel == "shift" else 1e-9)
    errs = []
    for _ in range(10):
        ctx = rng.uniform(-0.5, 0.5, 2) + k
        agent.episode_start()
        agent.set_context(ctx)
        errs.append(np.linalg.norm(agent.act(None, 0, eval_mode=True)[16:18] - (ctx - k) - c))
    assert np.median(errs) < 0.15
    # nothing changed in an image (no context): the mean context so far
    agent.episode_start()
    agent.set_context(np.full(2, np.nan))
    np.testing.assert_allclose(agent._episode_ctx, np.mean(agent.contexts, 0))


def test_relative_box_confines_seed_and_chosen_offsets_around_the_objects_estimated_shift():
    rng = np.random.default_rng(6)
    mask = np.zeros(23)
    mask[16:18] = 1
    agent = HeldOffsetAgent(4, 23, HeldOffsetConfig(context="table_change", seed_episodes=20, relative_box=0.3,
                                                     kernel="relative", candidates=512),
                            mask=mask, seed=0)
    k = np.array([3.0, -1.0])
    for _ in range(30):
        ctx = rng.uniform(-0.6, 0.6, 2) + k
        agent.episode_start()
        agent.set_context(ctx)
        a = agent.act(None, 0)[16:18]
        shift = ctx - np.mean(agent.contexts + [ctx], 0)
        assert np.all(np.abs(a - shift) <= 0.3 + 1e-9)  # within the half-width around the estimated shift
        agent.end_episode([float(-np.sum((a - shift - 0.1) ** 2))])
    assert agent.gp is not None  # the last 10 were chosen by the fitted GP, inside the box too


def test_wrist_prior_from_demonstrations_fits_an_affine_map_and_centres_the_relative_box():
    """Demonstrations whose wrist offsets are an affine map of their contexts (a biased estimate: the table_change
    context of a tall object lies off its true shift): the fitted prior recovers the map, the agent's estimated
    shift is that map (no mean context needed), the relative box is centred on it with the half-width prior_box
    (not relative_box) and the relative kernel's fixed map is its slope; fewer demonstrations than MIN_PRIOR_DEMOS,
    or contexts on a line, give no prior."""
    from tavi.learner.held_offset import MIN_PRIOR_DEMOS, fit_wrist_prior

    rng = np.random.default_rng(3)
    A = np.array([[0.9, 0.1], [-0.05, 1.1]])
    b = np.array([0.25, -0.2]) - np.array([3.0, -1.0]) @ A.T  # offset 0.25, -0.2 where the demo's object lay
    ctx = rng.uniform(-0.7, 0.7, (8, 2)) + [3.0, -1.0]
    images = np.arange(len(ctx))  # stand-ins: the context function below reads the demonstration's index
    fn = lambda obs: ctx[int(obs["image"])]
    prior = fit_wrist_prior(fn, images, ctx @ A.T + b + 0.003 * rng.normal(size=ctx.shape))
    np.testing.assert_allclose(prior[:2].T, A, atol=0.02)
    np.testing.assert_allclose(np.r_[3.0, -1.0, 1.0] @ prior, [0.25, -0.2], atol=0.02)
    assert fit_wrist_prior(fn, images[:MIN_PRIOR_DEMOS - 1], np.zeros((MIN_PRIOR_DEMOS - 1, 2))) is None
    on_a_line = lambda obs: np.array([float(obs["image"]), 2.0 * float(obs["image"])])
    assert fit_wrist_prior(on_a_line, images, np.zeros((8, 2))) is None
    nan = lambda obs: np.full(2, np.nan)  # nothing moved in any first image
    assert fit_wrist_prior(nan, images, np.zeros((8, 2))) is None

    mask = np.zeros(23)
    mask[16:18] = 1
    agent = HeldOffsetAgent(4, 23, HeldOffsetConfig(context="table_change", seed_episodes=6, relative_box=0.75,
                                                     prior_box=0.2, kernel="relative", candidates=4096),
                            mask=mask, seed=0, wrist_prior=prior)
    for _ in range(12):
        c = rng.uniform(-0.5, 0.5, 2) + [3.0, -1.0]
        est = c @ A.T + b
        np.testing.assert_allclose(agent._estimated_shift(c), est, atol=0.03)
        agent.episode_start()
        agent.set_context(c)
        a = agent.act(None, 0)[16:18]
        assert np.all(np.abs(a - agent._estimated_shift(c)) <= 0.2 + 1e-9)
        agent.end_episode([float(-np.sum((a - est) ** 2))])
    w = agent.gp.w.numpy() / agent.ctx_stats[1][None, :]
    np.testing.assert_allclose(w, prior[:2].T, atol=1e-6)  # the relative kernel's map: the prior's slope
    back = HeldOffsetAgent.from_policy_state(agent.policy_state())
    np.testing.assert_allclose(back.wrist_prior, prior)
    with pytest.raises(ValueError, match="wrist_prior"):
        HeldOffsetConfig(wrist_prior="exact")
    with pytest.raises(ValueError, match="prior_box"):
        HeldOffsetConfig(prior_box=-0.1)
    with pytest.raises(ValueError, match=r"\(3, 2\)"):
        HeldOffsetAgent(4, 23, HeldOffsetConfig(), mask=mask, wrist_prior=np.zeros(2))


def test_relative_kernel_and_box_settings_are_checked():
    with pytest.raises(ValueError, match="kernel relative needs context table_change"):
        HeldOffsetConfig(context="image_change", kernel="relative")
    with pytest.raises(ValueError, match="relative_box"):
        HeldOffsetConfig(relative_box=-0.1)


def test_a_saved_config_with_a_removed_setting_is_a_clear_error(image_encoder):
    d = TrainConfig(task="sponge_flipping", learner="held_offset", image_encoder=image_encoder).to_dict()
    d["held_offset"]["seed_relative"] = 0.6
    with pytest.raises(ValueError, match=r"run/config.json: unknown or removed held_offset settings \['seed_rel"):
        TrainConfig.from_dict(d, "run/config.json")


def test_a_long_run_fits_hyperparameters_on_a_bounded_subset_and_conditions_on_every_episode():
    """Beyond fit_episodes the marginal likelihood sees a seeded subset (the newest half and a draw of the rest),
    the posterior every episode; up to it the fit is the exact one (same choice)."""
    rng = np.random.default_rng(0)
    mask = np.zeros(23)
    mask[16:18] = 1

    def agent(n, fit_episodes):
        a = HeldOffsetAgent(4, 23, HeldOffsetConfig(fit_episodes=fit_episodes), mask=mask, seed=3)
        ctx = rng.uniform(-0.8, 0.8, (n, 2))
        off = np.clip(ctx + rng.uniform(-0.75, 0.75, (n, 2)), -1, 1)
        a.contexts, a.offsets = list(ctx), [o.astype(np.float32) for o in off]
        a.returns = [float(r) for r in np.exp(-8 * (((off - ctx) - [-0.3, 0.2]) ** 2).sum(1))]
        return a

    long = agent(60, fit_episodes=20)
    rows = long._fit_rows()
    assert len(rows) == 20 and len(set(rows)) == 20 and set(range(50, 60)) <= set(rows)
    assert np.array_equal(rows, long._fit_rows())  # seeded: a resumed run refits the same
    long._fit()
    assert long.gp.alpha.shape[0] == 60 and long.gp.L.shape == (60, 60)  # the posterior has every episode
    short = agent(20, fit_episodes=20)
    assert short._fit_rows() is None
    exact = HeldOffsetAgent(4, 23, HeldOffsetConfig(fit_episodes=10_000), mask=mask, seed=3)
    exact.contexts, exact.offsets, exact.returns = short.contexts, short.offsets, short.returns
    short._fit()
    exact._fit()
    x = np.concatenate([np.zeros((5, 2)), rng.uniform(-1, 1, (5, 2))], 1)
    assert np.allclose(short.gp.predict(x)[0], exact.gp.predict(x)[0])


def test_fit_episodes_must_be_positive():
    with pytest.raises(ValueError, match="fit_episodes"):
        HeldOffsetConfig(fit_episodes=0)


@pytest.mark.slow
def test_extrapolate_follows_the_shift_map_beyond_the_contexts_seen():
    """A 1-d load → 1-d offset bandit (best offset = 0.5 · load) trained on loads in [-0.6, 0.6]. Inside that range
    ``extrapolate`` chooses what the GP's posterior mean chooses; beyond it, the choice at the nearest load seen,
    moved along the learned shift map by the rest (clipped to the box)."""
    cfg = HeldOffsetConfig(context="image_change", kernel="shift", candidates=512, seed_episodes=10,
                           extrapolate=True)
    agent = HeldOffsetAgent(4, 2, cfg, mask=np.array([0.0, 1.0]), seed=0)
    rng = np.random.default_rng(3)
    for _ in range(24):
        load = rng.uniform(-0.6, 0.6)
        agent.episode_start()
        agent.set_context(np.array([load]))
        a = agent.act(None, step=0)
        agent.end_episode([-float((a[1] - 0.5 * load) ** 2) * 20])

    def choose(load):
        agent.episode_start(train=False)
        agent.set_context(np.array([load]))
        return float(agent.act(None, step=0, eval_mode=True)[1])

    def gp_choice(load):
        mean, _ = agent.values(np.array([load]), agent.candidates)
        return float(agent.candidates[int(np.argmax(mean)), 0])

    seen = np.array(agent.contexts)[:, 0]
    assert choose(0.3) == gp_choice(0.3) and abs(choose(0.3) - 0.15) < 0.1
    w = float(agent.gp.w.numpy()[0, 0]) * agent.ctx_stats[1][0] ** -1  # offset per unit load
    assert 0.3 < w < 0.7  # the learned shift map is the payoff's 0.5
    for load in (1.0, 1.6, -1.4):
        edge = seen.max() if load > 0 else seen.min()
        want = float(np.clip(gp_choice(edge) + w * (load - edge), -1, 1))
        assert choose(load) == pytest.approx(want, abs=1e-5)
        assert abs(choose(load) - 0.5 * load) < 0.2

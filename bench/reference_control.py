"""The reference's way of running SAC on a DeepMind Control task, for `fragflow bench control`.

JAX (jit-compiled updates, optax Adam) on dm_control's own suite, doing what fragflow does per
environment step (spec: continuous-control §2–§3): one stochastic action from the actor, one
environment step through the action-scale wrapper, the transition into a replay buffer, and one SAC
update on a batch drawn uniformly with replacement (critic step, actor step, temperature step, target
EMA). Runs in the throwaway environment of bench/setup_control_reference.sh; prints one JSON report.

Two passes over the same number of steps: the first with the whole update in one jit (the way a JAX
SAC runs; its steps per second is the reference's figure), the second with each sub-step jitted and
timed on its own (the split; the dispatches between them cost a little, so its total is not used).
"""

import argparse
import json
import math
import os
import time

os.environ.setdefault("MUJOCO_GL", "disable")
# One core, as fragflow is measured (`fragflow bench control` pins itself, and so this child, to one
# CPU; run alone, the script pins itself the same way): unpinned, JAX runs XLA's work on a second
# core beside Python's, at about 150 % CPU. Set before jax starts its threads, which inherit it.
if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {min(os.sched_getaffinity(0))})
# One thread, as fragflow is measured: XLA's CPU backend otherwise uses every core.
os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from dm_control import suite  # noqa: E402

GAMMA, EMA = 0.99, 0.995
MIN_LS, MAX_LS = -3.0, 2.0


def init_mlp(key, sizes):
    """Haiku's default Linear initialisation: truncated normal, stddev 1/sqrt(fan_in); zero biases."""
    params = []
    for fan_in, fan_out in zip(sizes[:-1], sizes[1:]):
        key, sub = jax.random.split(key)
        w = jax.random.truncated_normal(sub, -2.0, 2.0, (fan_in, fan_out)) / math.sqrt(fan_in)
        params.append((w, jnp.zeros(fan_out)))
    return params


def mlp(params, x):
    for w, b in params[:-1]:
        x = jax.nn.relu(x @ w + b)
    w, b = params[-1]
    return x @ w + b


def sample(actor, obs, eps, scale):
    """a = s tanh(mu + sigma eps) and ln pi(a|s), with the spec's log-sigma squashing."""
    out = mlp(actor, obs)
    k = eps.shape[-1]
    mu, x = out[..., :k], out[..., k:]
    log_std = MIN_LS + 0.5 * (MAX_LS - MIN_LS) * (jnp.tanh(x) + 1.0)
    u = mu + jnp.exp(log_std) * eps
    log_prob = (
        -0.5 * k * jnp.log(2 * jnp.pi)
        - log_std.sum(-1)
        - 0.5 * (eps**2).sum(-1)
        + (2 * jax.nn.softplus(2 * u) - jnp.log(4.0) - 2 * u).sum(-1)
        - k * jnp.log(scale)
    )
    return scale * jnp.tanh(u), log_prob


def q_min(critics, obs, act):
    x = jnp.concatenate([obs, act], -1)
    return jnp.minimum(mlp(critics[0], x), mlp(critics[1], x))[..., 0]


def make_steps(scale, target_entropy, learned):
    critic_opt, actor_opt, temp_opt = optax.adam(1e-3), optax.adam(3e-4), optax.adam(1e-4)

    def critic_step(state, batch, key):
        t = jnp.exp(state["log_t"])
        eps = jax.random.normal(key, batch["act"].shape)
        next_act, next_lp = sample(state["actor"], batch["next_obs"], eps, scale)
        v = q_min(state["targets"], batch["next_obs"], next_act) - t * next_lp
        y = jax.lax.stop_gradient(batch["rew"] + GAMMA * (1 - batch["term"]) * v)

        def loss(critics):
            x = jnp.concatenate([batch["obs"], batch["act"]], -1)
            return sum(((mlp(c, x)[..., 0] - y) ** 2).mean() for c in critics)

        value, grads = jax.value_and_grad(loss)(state["critics"])
        updates, opt = critic_opt.update(grads, state["critic_opt"])
        critics = optax.apply_updates(state["critics"], updates)
        return {**state, "critics": critics, "critic_opt": opt}, value

    def actor_step(state, batch, key):
        t = jnp.exp(state["log_t"])
        eps = jax.random.normal(key, batch["act"].shape)

        def loss(actor):
            act, lp = sample(actor, batch["obs"], eps, scale)
            return (t * lp - q_min(state["critics"], batch["obs"], act)).sum(), lp

        (value, lp), grads = jax.value_and_grad(loss, has_aux=True)(state["actor"])
        updates, opt = actor_opt.update(grads, state["actor_opt"])
        actor = optax.apply_updates(state["actor"], updates)
        return {**state, "actor": actor, "actor_opt": opt}, (value, -lp.mean())

    def temperature_step(state, batch, key):
        if not learned:
            return state, 0.0
        eps = jax.random.normal(key, batch["act"].shape)
        _, lp = sample(state["actor"], batch["obs"], eps, scale)
        entropy = jax.lax.stop_gradient(-lp.mean())

        def loss(log_t):
            return jnp.exp(log_t) * (entropy - target_entropy)

        value, grad = jax.value_and_grad(loss)(state["log_t"])
        updates, opt = temp_opt.update(grad, state["temp_opt"])
        log_t = jnp.clip(optax.apply_updates(state["log_t"], updates), -30.0, 30.0)
        return {**state, "log_t": log_t, "temp_opt": opt}, value

    def target_step(state):
        targets = jax.tree_util.tree_map(
            lambda q, p: EMA * q + (1 - EMA) * p, state["targets"], state["critics"]
        )
        return {**state, "targets": targets}

    def update(state, batch, key):
        k1, k2, k3 = jax.random.split(key, 3)
        state, _ = critic_step(state, batch, k1)
        state, _ = actor_step(state, batch, k2)
        state, _ = temperature_step(state, batch, k3)
        return target_step(state)

    def act(actor, obs, key):
        k = actor[-1][1].shape[0] // 2
        eps = jax.random.normal(key, (1, k))
        return sample(actor, obs[None], eps, scale)[0][0]

    opts = (critic_opt, actor_opt, temp_opt)
    return opts, {
        "update": jax.jit(update),
        "critic": jax.jit(critic_step),
        "actor": jax.jit(actor_step),
        "temperature": jax.jit(temperature_step),
        "targets": jax.jit(target_step),
        "act": jax.jit(act),
    }


def flatten(observation):
    return np.concatenate([np.asarray(v, dtype=np.float32).ravel() for v in observation.values()])


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("--task", default="cartpole-swingup")
    parser.add_argument("--scale", type=float, default=1.0)
    parser.add_argument("--learned", action="store_true", help="a learned temperature")
    parser.add_argument("--steps", type=int, default=2000)
    parser.add_argument("--warmup", type=int, default=1000)
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--seed", type=int, default=107)
    args = parser.parse_args()

    domain, task = args.task.split("-")
    env = suite.load(domain, task, task_kwargs={"random": args.seed})
    k = env.action_spec().shape[0]
    n = flatten(env.reset().observation).shape[0]
    scale = args.scale
    h_u, h_v = k * math.log(2 * scale), k * math.log(1e-3)
    if h_u <= h_v:
        h_v = h_u - 3
    target_entropy = 0.77 * h_u + 0.23 * h_v
    (critic_opt, actor_opt, temp_opt), fns = make_steps(scale, target_entropy, args.learned)

    key = jax.random.PRNGKey(args.seed)
    keys = jax.random.split(key, 4)
    critics = [init_mlp(keys[0], [n + k, 256, 256, 1]), init_mlp(keys[1], [n + k, 256, 256, 1])]
    actor = init_mlp(keys[2], [n, 256, 256, 2 * k])
    log_t = jnp.asarray(math.log(0.2), dtype=jnp.float32)
    state0 = {
        "critics": critics,
        "targets": jax.tree_util.tree_map(jnp.copy, critics),
        "actor": actor,
        "log_t": log_t,
        "critic_opt": critic_opt.init(critics),
        "actor_opt": actor_opt.init(actor),
        "temp_opt": temp_opt.init(log_t),
    }

    total = args.warmup + 2 * args.steps
    buf = {
        "obs": np.zeros((total, n), np.float32),
        "act": np.zeros((total, k), np.float32),
        "rew": np.zeros(total, np.float32),
        "next_obs": np.zeros((total, n), np.float32),
        "term": np.zeros(total, np.float32),
    }
    rng = np.random.default_rng(args.seed)
    size = 0
    obs = flatten(env.reset().observation)

    def env_step(action):
        nonlocal obs, size
        ts = env.step(np.clip(np.asarray(action, np.float64) / scale, -1.0, 1.0))
        nxt = flatten(ts.observation)
        buf["obs"][size], buf["act"][size], buf["rew"][size] = obs, action, ts.reward
        buf["next_obs"][size], buf["term"][size] = nxt, 0.0
        size += 1
        obs = flatten(env.reset().observation) if ts.last() else nxt

    for _ in range(args.warmup):
        env_step(rng.uniform(-scale, scale, k))

    def draw():
        idx = rng.integers(0, size, args.batch_size)
        return {name: jnp.asarray(v[idx]) for name, v in buf.items()}

    def block(tree):
        jax.tree_util.tree_map(lambda x: x.block_until_ready(), tree)

    # Compile everything before timing.
    key, sub = jax.random.split(key)
    block(fns["update"](state0, draw(), sub))
    block(fns["act"](state0["actor"], jnp.asarray(obs), sub))
    s, _ = fns["critic"](state0, draw(), sub)
    s, _ = fns["actor"](s, draw(), sub)
    s, _ = fns["temperature"](s, draw(), sub)
    block(fns["targets"](s))

    # Pass 1: the fused update.
    state = state0
    start = time.perf_counter()
    for _ in range(args.steps):
        key, k_act, k_upd = jax.random.split(key, 3)
        action = np.asarray(fns["act"](state["actor"], jnp.asarray(obs), k_act))
        env_step(action)
        state = fns["update"](state, draw(), k_upd)
    block(state)
    fused = time.perf_counter() - start

    # Pass 2: each part timed.
    parts = dict.fromkeys(["acting", "physics", "replay", "critic", "actor", "temperature"], 0.0)
    state = state0
    for _ in range(args.steps):
        key, k_act, k1, k2, k3 = jax.random.split(key, 5)
        t0 = time.perf_counter()
        action = np.asarray(fns["act"](state["actor"], jnp.asarray(obs), k_act))
        t1 = time.perf_counter()
        env_step(action)
        t2 = time.perf_counter()
        batch = draw()
        block(batch)
        t3 = time.perf_counter()
        state, _ = fns["critic"](state, batch, k1)
        state = fns["targets"](state)
        block(state)
        t4 = time.perf_counter()
        state, _ = fns["actor"](state, batch, k2)
        block(state)
        t5 = time.perf_counter()
        state, _ = fns["temperature"](state, batch, k3)
        block(state)
        t6 = time.perf_counter()
        for name, dt in zip(parts, [t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5]):
            parts[name] += dt

    print(
        json.dumps(
            {
                "steps": args.steps,
                "steps_per_second": args.steps / fused,
                "split_seconds_per_step": {name: v / args.steps for name, v in parts.items()},
                "jax": jax.__version__,
                "devices": [str(d) for d in jax.devices()],
            }
        )
    )


if __name__ == "__main__":
    main()

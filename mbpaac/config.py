"""The one source of truth for a training run's configuration.

Every knob of the sacred experiment is declared here once, with its thesis default, a
one-line description with units, and (where it is an enumeration) the allowed values.
Studies and the CLI only override these keys; `validate` refuses unknown keys and bad
values before anything runs. This module imports nothing heavy (no torch, no ALE), so the
study layer can check a study file cheaply.
"""
from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Any

from mbpaac import registry as R


class ConfigError(ValueError):
    """A bad configuration value. `key` names the offending key."""

    def __init__(self, key: str, message: str):
        super().__init__(f"config key '{key}': {message}")
        self.key = key


_NONE = object()


@dataclass(frozen=True)
class Key:
    default: Any
    doc: str
    allowed: tuple | None = None
    # A key added after runs were recorded, whose `neutral` value computes exactly what the code
    # did before the key existed: at that value it stays out of the run key (older runs keep
    # their identity). Keys that change what a run computes have no neutral value.
    neutral: Any = _NONE
    # A key that computes nothing in some runs (the DDM's init in a run without the DDM):
    # `inert(cfg)` true leaves it out of that run's key, so such runs keep their identity.
    inert: Any = None
    # the range of a number: low <= v (low < v when `above`), v <= high (v < high when `below`)
    low: float | None = None
    high: float | None = None
    above: bool = False
    below: bool = False

    def problem(self, value: Any) -> str | None:
        """What is wrong with `value` for this key alone (its type checked already), or None."""
        allowed = self.choices()
        if allowed is not None and value not in allowed:
            return f"{value!r} is not allowed; allowed: {', '.join(map(str, allowed))}"
        if isinstance(self.default, float) and not math.isfinite(value):
            return f"must be a finite number, got {value}"
        too_low = self.low is not None and (value <= self.low if self.above else value < self.low)
        too_high = self.high is not None and (value >= self.high if self.below
                                              else value > self.high)
        if not (too_low or too_high):
            return None
        if self.low == 1 and self.high is None and isinstance(self.default, int):
            return f"must be a positive integer, got {value}"
        span = [f"{'>' if self.above else '>='} {self.low}"] if self.low is not None else []
        span += [f"{'<' if self.below else '<='} {self.high}"] if self.high is not None else []
        return f"must be {' and '.join(span)}, got {value}"

    def choices(self) -> tuple | None:
        """The allowed values: a tuple, or read from a registry now (`allowed` a callable),
        so a bonus registered after this module loaded is allowed too."""
        return self.allowed() if callable(self.allowed) else self.allowed


# Short names of the thesis's five games -> ALE ROM ids (any other ALE ROM id works too).
THESIS_GAMES = {
    "Pong": "pong",
    "Breakout": "breakout",
    "Seaquest": "seaquest",
    "Qbert": "qbert",
    "MontezumaRevenge": "montezuma_revenge",
}
# Random-play scores (thesis Table 6.2), used by the report to shift curves.
RANDOM_SCORES = {"Pong": -20.7, "Breakout": 1.7, "Seaquest": 68.4, "Qbert": 163.9,
                 "MontezumaRevenge": 0.0}

# Phases of the training loop whose wall-time shares every log window records
# (perf/frac_<phase>; `other` = logs, checkpoints). The report reads them from here.
PHASES = ("act", "env", "bonus", "learn", "ddm", "other")

# Allowed values of the swappable parts come from their registries (mbpaac/registry.py),
# read when a config is checked
NETWORKS = R.NETWORKS.names
AE_ARCHS = R.AUTOENCODERS.names


def BONUSES() -> tuple[str, ...]:
    return ("none",) + R.BONUSES.names()


DDM_BONUSES = R.BONUSES.tagged("ddm")         # the parts bonus = "mix" can combine
PRECISIONS = ("auto", "fp32", "bf16")
OPTIMIZERS = R.OPTIMIZERS.names

MAX_THREADS = 256             # torch_threads / env_threads: beyond any CPU this runs on


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity: a scheduler's or taskset's
    limit), which "0 = one per core" and the launchers' defaults mean; os.cpu_count() counts
    the machine's, which a job confined to 2 of 64 cores would oversubscribe 32 times."""
    try:
        return len(os.sched_getaffinity(0)) or 1
    except (AttributeError, OSError):   # no affinity on this platform (macOS)
        return os.cpu_count() or 1
SEED_LIMIT = 2**31 - 1        # the ALE vector env's seeds are 32-bit signed
EVAL_SEED_OFFSET = 2_000_000  # periodic evaluations seed their envs seed + 2M + step

SCHEMA: dict[str, Key] = {
    # --- environment (thesis 5.2, Appendix A) ---
    "game": Key("Breakout", "ALE game: a thesis short name (Pong, Breakout, Seaquest, Qbert, "
                "MontezumaRevenge) or any ALE ROM id such as 'space_invaders'"),
    "n_envs": Key(32, "number of parallel environments n_e", low=1),
    "env_threads": Key(0, "C++ threads stepping the envs (0 = one per core)",
                       low=0, high=MAX_THREADS),
    "env_overlap": Key(False, "step the envs as two halves, each half's step overlapped with the "
                       "policy acting for the other and the next rollout's first step with the "
                       "bonus model's round (the same envs, seeds and policy; the random draws "
                       "come in another order, so not the same run as False)", neutral=False),
    "frame_skip": Key(4, "action repeat, max over the last 2 frames [frames]", low=1),
    "noop_max": Key(30, "random no-ops at each reset, at most [actions]", low=0),
    "repeat_action_probability": Key(0.0, "sticky actions; thesis code 0.0, ALE v5 uses 0.25",
                                     low=0.0, high=1.0, below=True),
    "fire_reset": Key(False, "press FIRE on reset (the thesis code did not)"),
    "max_episode_frames": Key(108_000, "episode truncation [emulator frames] (30 min)", low=1),
    # --- PAAC (thesis 2.4.3, Appendix B) ---
    "network": Key("nips", "policy/value network", NETWORKS),
    "init": Key("torch", "policy-net init: torch = U(+-1/sqrt(fan_in)) as the PAAC/thesis code; "
                "orthogonal = gain sqrt 2 torso, 0.01 policy, 1 value, zero biases (A2C practice)",
                ("torch", "orthogonal")),
    "t_max": Key(5, "rollout length per update [steps per env]", low=1),
    "gamma": Key(0.99, "discount factor", low=0.0, high=1.0),
    "lr": Key(0.0224, "RMSProp initial learning rate, annealed linearly to 0 over "
              "lr_annealing_steps", low=0.0, above=True),
    "lr_annealing_steps": Key(0, "agent steps over which lr falls linearly to 0 (0 = "
                              "total_steps; the thesis code: 80M in every run, Pong's 40M "
                              "ones included)", neutral=0, low=0),
    "optimizer": Key("rmsprop_tf", "policy optimiser: rmsprop_tf = TensorFlow's RMSProp as Appendix "
                     "B names it (mean square starts at 1, eps inside the sqrt); rmsprop_torch = "
                     "torch.optim.RMSprop (eps outside, starts at 0)", OPTIMIZERS),
    "rms_alpha": Key(0.99, "RMSProp decay", low=0.0, high=1.0),
    "rms_eps": Key(0.1, "RMSProp epsilon", low=0.0),
    "entropy_coef": Key(0.01, "entropy regularisation weight", low=0.0),
    "value_coef": Key(0.25, "weight of the summed squared value error: the code's "
                      "0.5 * tf.nn.l2_loss(R - V) = 0.25 * sum (A2C recipe: 0.5)", low=0.0),
    "clip_norm": Key(40.0, "global gradient-norm clip", low=0.0, above=True),
    "total_steps": Key(80_000_000, "training budget [agent steps, summed over envs]", low=1),
    "seed": Key(0, "seed of torch, numpy and the environments", low=0),
    "device": Key("auto", "torch device: auto (cuda if present, else cpu), cpu, cuda, cuda:N"),
    "torch_threads": Key(0, "torch intra-op threads on CPU (0 = one per core)",
                         low=0, high=MAX_THREADS),
    # --- tracking ---
    "log_every": Key(10_000, "scalar logging interval [agent steps]; left unset in a run of "
                     "fewer total_steps, a tenth of them (whole rollouts, at least one)", low=1),
    "max_episodes_per_log": Key(64, "at most this many episode returns are logged per "
                                "log_every window (a uniform subsample; bounds the metrics record)",
                      low=1),
    "checkpoint_every": Key(500_000, "checkpoint interval [agent steps]; left unset in a run "
                            "of fewer total_steps, a quarter of them (whole rollouts, at least "
                            "one)", low=1),
    "eval_episodes": Key(30, "episodes of the final evaluation (stochastic policy, no-op starts)",
                         low=0),
    "eval_max_frames": Key(108_000, "truncation of evaluation episodes [emulator frames]", low=1),
    "eval_every": Key(0, "periodic evaluation interval [agent steps], the final evaluation's "
                      "protocol; 0 = off (the thesis: final evaluation only)", neutral=0, low=0),
    # --- deep dynamics model (thesis 4.1, 5.3, 5.4) ---
    "bonus": Key("none", "intrinsic reward: none (plain PAAC); the DDM's al, dl, du, bdu, or mix "
                 "(a weighted sum, bonus_mix); the field's icm, rnd, disagreement; plugins "
                 "(mbpaac/registry.py)", BONUSES),
    "bonus_mix": Key("", "bonus = mix: 'part=weight,...' of DDM bonuses, e.g. 'dl=1.0,du=0.5'; "
                     "each part normalised as when alone (7.3.3)", neutral=""),
    "extrinsic": Key(True, "learn from the game reward (False: intrinsic reward only, 6.4.3)"),
    "ae_arch": Key("cd", "autoencoder architecture", AE_ARCHS),
    "latent_dim": Key(256, "autoencoder latent size |z|", low=1),
    "ddm_init": Key("keras", "autoencoder init: keras = glorot_uniform weights and zero biases "
                    "on every AE layer (the code's Keras-1 layers); torch = torch's defaults. "
                    "The TPM always gets U(+-1/sqrt(fan_in)) weights and biases (the code's "
                    "`fc`, torch's default)", ("keras", "torch"), inert=lambda c: not uses_ddm(c)),
    "vcd_norm": Key("bce_kl", "VCD's AL normalisers and stochastic adjustment: bce_kl = over "
                    "the round's per-sample BCE + KL (the code's VCD loss), bce = over the BCE "
                    "alone", ("bce_kl", "bce"), inert=lambda c: not _uses_ae_normaliser(c)),
    "attention_loss": Key(True, "difference-based attention loss (eq. 4.1); False = plain MSE"),
    "attention_mu": Key(4.0, "attention weight mu: unchanged pixels mu, changed 2*mu",
                        low=0.0, above=True),
    "attention_signed": Key(False, "thesis-code variant: factor 2*(ceil(x_{t+1} - x_t) + 1), "
                            "i.e. only pixels that get brighter (an object moves in) count"),
    "ddm_lr": Key(5e-4, "Adam learning rate of AE and TPM", low=0.0, above=True),
    "tpm_width": Key(512, "TPM hidden width (text 512, thesis code 1024)", low=1),
    "tpm_dropout": Key(0.05, "TPM dropout rate (text 0.05, thesis code 0.1)",
                       low=0.0, high=1.0, below=True),
    "tpm_head_tanh": Key(True, "tanh on the TPM output layer (as the thesis code)"),
    "heads": Key(1, "bootstrap heads of the TPM (BDU: 10)", low=1),
    "mc_passes": Key(30, "MC-dropout passes T for DU/BDU", low=1),
    "du_scale": Key(1.0, "multiplier of the DU/BDU std (thesis code: 2.0)", low=0.0, above=True),
    "replay_capacity": Key(16_000, "replay FIFO size [observations] (text 16k, code 64k)", low=1),
    "ddm_warmup": Key(16_000, "agent steps before the first DDM training round", low=0),
    "ddm_every": Key(5_120, "DDM training interval [agent steps]", low=1),
    "ddm_batches": Key(100, "minibatches per DDM training round", low=1),
    "ddm_batch_size": Key(32, "transitions per DDM minibatch", low=1),
    "ddm_precision": Key("auto", "DDM compute precision: auto (bf16 where supported), fp32, "
                         "bf16; losses and bonuses are accumulated in fp32", PRECISIONS),
    "stochastic_adjust": Key(False, "multiply DL/DU/BDU by clip(L_AE / mean L_AE, 0.5, 2) (4.2.1)"),
    "beta_start": Key(0.1, "bonus scale beta at step 0", low=0.0),
    "beta_end": Key(1e-4, "bonus scale beta at the end of the schedule", low=0.0),
    "beta_horizon": Key(0, "steps over which beta falls linearly (0 = total_steps, the text; "
                        "thesis code max(1e-4, 0.1 - step/40e6) = horizon 3_996_000)", low=0),
    "bonus_clip": Key(0.1, "clip of beta*bonus to [-c, c] (thesis code)", low=0.0, above=True),
    "sample_every": Key(250_000, "interval of AE/DDM image samples [agent steps]", low=1),
    "ddm_replay": Key("uniform", "DDM replay sampling: uniform (the thesis) or prioritised by "
                      "each transition's last TPM loss (Schaul et al. 2015; 7.3.1)",
                      ("uniform", "prioritised"), neutral="uniform"),
    "replay_alpha": Key(0.6, "prioritised replay: priority exponent alpha (Schaul's 0.6)",
                        neutral=0.6, low=0.0, above=True),
    # --- the field's baselines (bonus = icm, rnd, disagreement); trained once per rollout ---
    "icm_lr": Key(1e-3, "ICM Adam learning rate (Pathak et al. 2017)", neutral=1e-3,
                  low=0.0, above=True),
    "icm_forward_weight": Key(0.2, "ICM beta: loss = (1 - beta) L_inverse + beta L_forward",
                              neutral=0.2, low=0.0, high=1.0),
    "rnd_lr": Key(1e-4, "RND predictor Adam learning rate (Burda et al. 2018)", neutral=1e-4,
                  low=0.0, above=True),
    "rnd_update_fraction": Key(0.25, "RND: fraction of each rollout the predictor trains on",
                               neutral=0.25, low=0.0, above=True, high=1.0),
    "rnd_gamma": Key(0.99, "RND: discount of the intrinsic return whose std normalises the "
                     "bonus", neutral=0.99, low=0.0, high=1.0),
    "ensemble_size": Key(5, "disagreement: forward models k (Pathak et al. 2019)", neutral=5,
                         low=2),
    "disagreement_lr": Key(1e-4, "disagreement Adam learning rate", neutral=1e-4,
                           low=0.0, above=True),
}

DEFAULTS: dict[str, Any] = {k: v.default for k, v in SCHEMA.items()}

def rom_id(game: str) -> str:
    """Map a game name to its ALE ROM id, or raise ConfigError naming the allowed values."""
    if game in THESIS_GAMES:
        return THESIS_GAMES[game]
    from ale_py import roms

    ids = roms.get_all_rom_ids()
    if game in ids:
        return game
    raise ConfigError("game", f"unknown game {game!r}; allowed: the thesis games "
                      f"{', '.join(THESIS_GAMES)} or an ALE ROM id ({len(ids)} shipped, "
                      f"e.g. {', '.join(sorted(ids)[:5])}, ...)")


def _type_ok(value: Any, default: Any) -> bool:
    if isinstance(default, bool):
        return isinstance(value, bool)
    if isinstance(default, int):
        return isinstance(value, int) and not isinstance(value, bool)
    if isinstance(default, float):
        return isinstance(value, (int, float)) and not isinstance(value, bool)
    return isinstance(value, type(default))


def schema_for(updates: dict | None) -> dict[str, Key]:
    """The keys a config of `updates` has: SCHEMA, plus the keys its bonus declares when the
    bonus is a plugin (registry.Registry.declared_keys: the part owns its settings; reading
    them imports the plugin's module, a built-in's nothing). A declared key that is not a Key
    or that a core key already names is refused."""
    bonus = (updates or {}).get("bonus", SCHEMA["bonus"].default)
    if not isinstance(bonus, str) or bonus not in R.BONUSES:
        return SCHEMA
    own = R.BONUSES.declared_keys(bonus)
    for key, spec in own.items():
        if key in SCHEMA:
            raise ConfigError(key, f"declared by bonus {bonus!r} but a core key of "
                              "mbpaac.config.SCHEMA already (rename the bonus's key)")
        if not isinstance(spec, Key):
            raise ConfigError(key, f"declared by bonus {bonus!r} as a "
                              f"{type(spec).__name__}, not a mbpaac.config.Key")
    return {**SCHEMA, **own} if own else SCHEMA


def check_keys(updates: dict, schema: dict[str, Key] | None = None) -> None:
    """Unknown keys and wrong types fail here, before any run starts."""
    schema = schema_for(updates) if schema is None else schema
    for key, value in updates.items():
        if key not in schema:
            raise ConfigError(key, f"unknown key; allowed keys: {', '.join(schema)}")
        default = schema[key].default
        if not _type_ok(value, default):
            raise ConfigError(key, f"expected {type(default).__name__}, got "
                              f"{type(value).__name__} {value!r}")


def resolve_with(schema: dict[str, Key], updates: dict | None) -> dict:
    """schema's defaults overridden by `updates`: unknown keys, wrong types and values that
    break a key's own constraint (allowed values, range) fail here, naming the key."""
    updates = dict(updates or {})
    check_keys(updates, schema)
    cfg = {**{k: v.default for k, v in schema.items()}, **updates}
    for key, spec in schema.items():
        why = spec.problem(cfg[key])
        if why:
            raise ConfigError(key, why)
    return cfg


def resolve(updates: dict | None = None) -> dict:
    """Defaults overridden by `updates`, validated. Returns a new dict. A run shorter than
    the default log or checkpoint interval, with that interval left unset, logs every tenth
    and checkpoints every quarter of its steps (SHORT_RUN_FRACTIONS): `train with
    total_steps=2000` runs as it reads. Longer runs keep the defaults (and their run keys)."""
    cfg = resolve_with(schema_for(updates), updates)
    given = set(updates or {})
    rollout = cfg["n_envs"] * cfg["t_max"]
    for key, part in SHORT_RUN_FRACTIONS.items():
        if key not in given and cfg["total_steps"] < cfg[key]:
            cfg[key] = max(rollout, cfg["total_steps"] // part // rollout * rollout)
    _check_together(cfg)
    return cfg


SHORT_RUN_FRACTIONS = {"log_every": 10, "checkpoint_every": 4}  # a short run's intervals


def validate(cfg: dict) -> None:
    """Check every value of a full config; raise ConfigError naming the first bad key."""
    schema = schema_for(cfg)
    check_keys(cfg, schema)
    for key, spec in schema.items():
        why = spec.problem(cfg[key])
        if why:
            raise ConfigError(key, why)
    _check_together(cfg)


def _check_together(cfg: dict) -> None:
    """The rules that tie keys together (each key's own constraint is checked already)."""
    rom_id(cfg["game"])
    rollout = cfg["n_envs"] * cfg["t_max"]
    if cfg["total_steps"] < rollout:
        raise ConfigError("total_steps", f"{cfg['total_steps']} is less than one rollout "
                          f"(n_envs x t_max = {rollout} agent steps)")
    if cfg["log_every"] > cfg["total_steps"]:
        raise ConfigError("log_every", f"{cfg['log_every']} is more than total_steps "
                          f"({cfg['total_steps']}): the run would log nothing")
    if cfg["env_overlap"] and (cfg["n_envs"] < 2 or cfg["n_envs"] % 2):
        raise ConfigError("env_overlap", f"True needs an even n_envs of at least 2 (two halves), "
                          f"got n_envs={cfg['n_envs']}")
    # the envs are seeded with seed + step (and + 1M, + 2M + step for evaluations): int32
    top = SEED_LIMIT - EVAL_SEED_OFFSET - cfg["total_steps"] - cfg["n_envs"]
    if cfg["seed"] > top:
        raise ConfigError("seed", f"{cfg['seed']} is too large: the environments' seeds "
                          f"(seed + step + {EVAL_SEED_OFFSET:,}) must stay below 2^31; "
                          f"allowed: 0..{max(top, 0):,} for total_steps {cfg['total_steps']:,}")
    if uses_ddm(cfg):
        if cfg["ddm_batch_size"] > cfg["replay_capacity"]:
            raise ConfigError("ddm_batch_size", f"{cfg['ddm_batch_size']} is more than the "
                              f"replay holds (replay_capacity {cfg['replay_capacity']})")
        shortest = cfg["frame_skip"] * (cfg["noop_max"] + 3)
        if cfg["max_episode_frames"] < shortest:
            raise ConfigError("max_episode_frames", f"{cfg['max_episode_frames']} frames leave "
                              "no (x_{t-1}, x_t, x_{t+1}) transition in an episode for the DDM; "
                              f"allowed: >= frame_skip x (noop_max + 3) = {shortest}")
    _check_mix(cfg)
    parts = mix_parts(cfg)
    if cfg["heads"] > 1 and "bdu" not in parts:
        raise ConfigError("heads", f"heads={cfg['heads']} needs bonus='bdu' (bonus "
                          f"{cfg['bonus']!r} has no heads); allowed: 1, or bonus=bdu")
    if "bdu" in parts and cfg["heads"] < 2:
        raise ConfigError("heads", "bonus='bdu' needs heads >= 2 (the thesis used 10)")
    if {"du", "bdu"} & set(parts) and cfg["mc_passes"] < 2:
        raise ConfigError("mc_passes", f"DU/BDU need T >= 2 MC passes, got {cfg['mc_passes']}")
    if not cfg["extrinsic"] and cfg["bonus"] == "none":
        raise ConfigError("extrinsic", "extrinsic=False needs a bonus other than 'none' "
                          "(there would be no reward at all)")
    dev = cfg["device"]
    if not (dev in ("auto", "cpu", "cuda") or (dev.startswith("cuda:") and dev[5:].isdigit())):
        raise ConfigError("device", f"{dev!r}; allowed: auto, cpu, cuda, cuda:N")


def is_ddm_bonus(bonus: str) -> bool:
    """Whether `bonus` is computed by the thesis's deep dynamics model (AL, DL, DU, BDU or a
    mix of them): the one place that says so."""
    return bonus == "mix" or bonus in DDM_BONUSES


def _uses_ae_normaliser(cfg: dict) -> bool:
    """Whether a VCD run reads the AE-loss normalisers (AL, or the stochastic adjustment)."""
    return (cfg["ae_arch"] == "vcd" and uses_ddm(cfg)
            and ("al" in mix_parts(cfg) or cfg["stochastic_adjust"]))


def uses_ddm(cfg: dict) -> bool:
    """Whether the run trains the deep dynamics model."""
    return is_ddm_bonus(cfg["bonus"])


def mix_parts(cfg: dict) -> dict[str, float]:
    """{DDM bonus: weight} a run sums: bonus_mix's parts for bonus = "mix", else {bonus: 1}."""
    if cfg["bonus"] != "mix":
        return {cfg["bonus"]: 1.0}
    parts: dict[str, float] = {}
    for item in filter(None, (p.strip() for p in cfg["bonus_mix"].split(","))):
        name, eq, weight = (t.strip() for t in item.partition("="))
        try:
            w = float(weight) if eq else float("nan")
        except ValueError:
            w = float("nan")
        if not eq or not w > 0:
            raise ConfigError("bonus_mix", f"{item!r} is not part=weight with a weight > 0 "
                              "(e.g. 'dl=1.0,du=0.5')")
        if name not in DDM_BONUSES:
            raise ConfigError("bonus_mix", f"unknown part {name!r}; allowed: "
                              f"{', '.join(DDM_BONUSES)} (bonuses of the one DDM)")
        if name in parts:
            raise ConfigError("bonus_mix", f"part {name!r} is listed twice")
        parts[name] = w
    if not parts:
        raise ConfigError("bonus_mix", "bonus='mix' needs at least one part, e.g. 'dl=1.0,du=0.5'")
    if "du" in parts and "bdu" in parts:
        raise ConfigError("bonus_mix", "du and bdu share one TPM; mix at most one of them")
    return parts


def _check_mix(cfg: dict) -> None:
    if cfg["bonus"] != "mix" and cfg["bonus_mix"]:
        raise ConfigError("bonus_mix", f"is set ({cfg['bonus_mix']!r}) but bonus="
                          f"{cfg['bonus']!r}; set bonus='mix' or leave bonus_mix empty")
    mix_parts(cfg)


# How a run executes, not what it computes: left out of its identity (the launcher sets them).
# A checkpoint changes nothing a run computes unless the run is killed and resumed.
RUNTIME_KEYS = ("torch_threads", "env_threads", "checkpoint_every")


def run_key(cfg: dict) -> str:
    """A stable 10-hex-digit hash of a full resolved config (same across processes),
    RUNTIME_KEYS, keys at their neutral value and keys inert in this run excluded."""
    import hashlib
    import json

    blob = json.dumps({k: cfg[k] for k in sorted(cfg) if counts_in_key(cfg, k)},
                      sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:10]


def counts_in_key(cfg: dict, k: str) -> bool:
    """Whether key k of the resolved `cfg` is part of its run key: not a runtime key, not at
    its neutral value, not inert in this run. A record written before such a key existed
    lacks it, and means the same run."""
    spec = SCHEMA.get(k)
    if k in RUNTIME_KEYS:
        return False
    if spec is None:
        return True
    return not ((spec.neutral is not _NONE and cfg[k] == spec.neutral)
                or (spec.inert is not None and spec.inert(cfg)))

"""Phase two's settings in one place: the PPO hyperparameters and the task env options it trains on.

Every field is a `dex train` flag of the same name (``--n-steps``, ``--hand-action`` ...); the
whole `RLSettings` is stored in the run artifact, so a run says exactly what it trained with.

Defaults, and where they come from (dexart-benchmark.md: DexArt's PPO; ppo-on-cpu.md: costs on
this machine; README "Phase two" for the runs behind each choice):

* PPO as DexArt: clip 0.2, gamma 0.99, lambda 0.95, entropy 0, value 0.5, grad-norm 0.5, batch
  500, 10 epochs; heads 64-64 ReLU on the shared smallpn + state-MLP features.
* ``n_envs`` 4 env worker processes x ``n_steps`` 500 = 2000 samples per update (DexArt: 10 x
  2000): on 2 cores, 4 processes keep both cores busy while the policy's rollout inference runs,
  and an update every 2000 steps gives 50 updates in 0.1 M steps.
* ``lr`` 3e-4 (DexArt 1e-4, whose 20000-sample rollouts average over more), ``lr_schedule``
  "constant" (DexArt's); "linear" anneals it to 0 at the run's last step (SB3's
  ``LinearSchedule``: each update's rate is ``lr`` times the share of ``--steps`` left after its
  rollout, so a run extended with ``--resume --steps`` continues from the longer run's schedule).
  Toilet from the grasp prior, seed 0, linear: 42.5 % of 80 TRAIN episodes against 68.8 %
  constant (results/choices/toilet-grasp-lr-linear-100k): not chosen.
* ``log_std_init`` -1 (action noise std 0.37 in the [-1, 1] action scale; SB3's default 0 is
  std 1): the noise is a learned parameter, but in 100 k steps at lr 3e-4 it stays where it
  starts (the std-1 runs ended at log std -0.1 to 0.06 on every dimension), and at std 1 the
  relative hand action jitters each finger by half its range every step, so the training
  episodes seldom keep the grasp they start in (toilet: 12-32 % training success). Toilet from
  the grasp prior at -1: 68.8 % on 80 TRAIN episodes against 48.7 %, 67.5 % on 120 test
  episodes against 35.0 %. Laptop at -1 did not gain: 7.5 % on 80 TRAIN episodes against
  16.3 %, 12.5 % on 120 test episodes against 13.3 %; its lid opens further (mean final
  progress 0.86-0.88 against 0.61-0.63) and the palm still misses it (results/choices/).
* ``norm_reward``: returns scaled by a running estimate of their spread (SB3's VecNormalize,
  rewards only), which kept the first runs from collapsing.
* ``hand_action`` "relative", ``grasp_start`` "execute": an action of 0 holds the hand closed on
  the planned grasp; with DexArt's absolute targets an action of 0 opens the hand to mid-range
  at the first step and the grasp prior is thrown away.
* ``finger_target`` "part_surface": r_finger pulls each fingertip to the functional part's
  surface, which the executed grasp already touches; to the goal point (the paper's red ball),
  it pulls the hand off the planned grasp, which is often far along the lid from the ball. On
  20 k steps from the grasp start (laptop, TRAIN placements, results/choices/): mean progress
  0.62 against 0.27.
* ``grasp_bonus`` 1.0 with ``grasp_bonus_scale`` "progress" and ``palm_weight`` 5 (ours; the
  paper's reward has neither): success is "progress > 0.95 while grasped", and trained laptop
  policies opened the lid fully with the palm off it (the executed grasps start with the palm
  5-10 cm from the lid); a flat bonus was learned as "press the palm on the closed lid and hold"
  (results/choices/laptop-grasp-flat-bonus-80k), so the bonus pays in proportion to progress.
* ``palm_bonus`` 1.0 (ours): per step with the palm on the part, times progress (laptop and
  faucet only). The 100 k laptop policy without it flicked the lid open in about 20 steps and
  let go (at progress > 0.9: 0.5-1.4 finger groups on the lid, the palm 3-9 cm off it); with
  it, success on 80 TRAIN episodes 16.3 % against 7.5 % (results/choices/). ``progress_gate``
  stays "none": gated on two finger groups, the policy held the lid and stopped opening it
  (0 % and progress 0.12-0.21 to 50 k); from a palm-pressed start (``grasp_press_s`` 0.6),
  gated on "grasped" it held the lid with the palm shut (0 % of 80 TRAIN episodes), and with
  ``progress_gate_floor`` 0.3 the same (0 %, progress 0.20). ``palm_lambda`` stays at the
  fingertips' 3 cm: with the palm pulled to 2 mm (and std 0.37) the laptop made 7.5 % of 80
  TRAIN episodes, as without it.
* ``grasp_press_s`` 0 and ``twist_origin`` "palm" (off): the laptop's palm pressed toward the
  lid before the first step (0.3 s) gave 8.3 % of 120 test episodes at 100 k, and with the
  action's turns about the hinge 7.5 %, against 12.5 % without either (results/choices/), though
  a fixed hinge turn from the pressed start succeeds on 3-4 of 10 train placements
  (bench/hinge_turn.py).
* ``completion`` "per_step" with ``completion_delta`` 0.01 (the reward's default): ending the
  laptop's episode at success with a one-time delta 1.2 (H - t) bonus, as DexArt's laptop and
  faucet envs do, gave 6.7 % of 120 test episodes at 100 k against 12.5 %, and with progress
  also gated on "grasped" the lid stopped opening (0 % to 50 k) (results/choices/).
* ``n_epochs`` 10 (DexArt's): 5 epochs is 3.3x plain SB3's speed against 2.3-2.6x (bench/train.py)
  and stayed above plain SB3 at equal steps on the toilet (48.3 % against 22.5 % of 120 test
  episodes) but below 10 epochs (68.3 %), one seed each: ``--n-epochs 5`` is the fast option.
* ``palm_frame`` "task" (the bucket's r_palm against its body, not its bail): the scripted
  bucket solution, which keeps the palm's orientation while the bail turns in its hook, paid
  -159 of r_palm over an episode against the bail, and the bucket run learned to leave the
  bail lying (0 % to 110 k, results/bucket/README); runs stored before the setting read "part".
* The pretrained backbone is loaded after SB3 builds the policy: SB3's orthogonal init would
  otherwise replace it (runs made before this fix, in results/choices/, trained without it).
* ``pick_bf16`` off: on this machine's AVX2 CPU (no native bfloat16) the bfloat16 winner search
  is several times slower than float32 (bench/pointnet.py), not faster as ppo-on-cpu.md measured.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from stages.core.errors import ConfigError, check_range
from stages.sim.tasks.config import INIT_MODES, EnvConfig, RewardConfig, check_choice

LR_SCHEDULES: tuple[str, ...] = ("constant", "linear")
# What a setting added later meant in runs stored before it (their behaviour then).
_ABSENT: dict[str, Any] = {"lr_schedule": "constant", "grasp_bonus": 0.0, "grasp_bonus_scale": "flat", "palm_weight": 1.0,
                           "palm_lambda": -0.03, "palm_bonus": 0.0, "progress_gate": "none", "progress_gate_floor": 0.0, "palm_frame": "part",
                           "completion": "per_step", "completion_delta": 0.01}


@dataclass(frozen=True)
class RLSettings:
    """PPO and environment settings of one training run (see the module docstring).

    Attributes:
        n_envs: env worker processes (one torch thread each).
        n_steps: env steps per worker per rollout; a rollout is ``n_envs * n_steps`` samples.
        batch_size: samples per minibatch.
        n_epochs: passes over each rollout.
        lr: Adam learning rate (at the start, with ``lr_schedule`` "linear").
        lr_schedule: "constant", or "linear": annealed to 0 at the run's last step.
        gamma: discount.
        gae_lambda: GAE's lambda.
        clip_range: PPO's ratio clip.
        ent_coef: entropy bonus weight.
        vf_coef: value loss weight.
        max_grad_norm: gradient norm clip.
        log_std_init: initial log standard deviation of the Gaussian policy (action noise).
        norm_reward: scale rewards by the running spread of the discounted return.
        update_threads: torch threads during the PPO update (the envs wait meanwhile).
        rollout_threads: torch threads of the rollout's policy inference (the envs step meanwhile).
        gather_max: the max-pool by gather (ppo-on-cpu.md: exact, the same value and gradient);
            off, the plain ``nn.Linear`` on (B, N, 3) then max (the paper's network as written).
        pick_bf16: find the max-pool's winning points with a bfloat16 matmul (value and gradient
            stay float32; near-ties may pick the runner-up point), ppo-on-cpu.md's fastest
            variant that keeps every point and epoch.
        hand_action: the env's hand action, "absolute" (DexArt) or "relative" to the start.
        hand_action_scale: the relative action's reach (fraction of each joint's half-range).
        grasp_start: "teleport" or "execute" (close the planned grasp before the first step).
        grasp_press_s: after closing, the palm driven out of its face this long (s; 0: not), so
            the episode starts with the palm pressed on the part.
        grasp_press_mps: the press's speed.
        twist_origin: "palm" (DexArt) or "part_axis": the action's angular velocity turns the
            palm about the functional joint's axis (see `EnvConfig`).
        finger_target: what r_finger measures each fingertip's distance to: "goal_point" (the
            part's red ball, as the paper) or "part_surface" (the closest point of the
            functional part).
        grasp_bonus: reward per step while the task's "grasped" rule holds (ours; 0 is the
            paper's reward).
        grasp_bonus_scale: "flat", or "progress": the bonus times the task's progress.
        palm_weight: weight of the palm's distance to the part in r_finger (part_surface, tasks
            whose success needs the palm on the part; the fingertips' weight is 1).
        palm_lambda: ceiling of the palm's -distance in that term (m, <= 0; the fingertips'
            is the reward's lambda, -0.03).
        palm_bonus: reward per step while the palm touches the functional part, times the
            task's progress (ours; laptop and faucet, whose success needs the palm on it).
        progress_gate: when r_co's progress pays: "none" (always, the paper's), "fingers"
            (while the grasp rule's number of finger groups touch the part) or "grasped".
        progress_gate_floor: the share of progress paid while the gate's rule does not hold
            (0: none; 1: as ungated).
        palm_frame: what r_palm holds the palm's turn to: "task" (the functional part; the
            bucket's base, whose bail turns in the hook), "part" or "base".
        completion: how r_co's completion bonus delta (H_s - H_c) pays: "per_step" (on every
            step that succeeds; the episode runs on) or "terminal" (once: the episode ends at
            its first success, as DexArt's laptop and faucet envs).
        completion_delta: delta.
        horizon: env steps per episode (DexArt 250).
        solver_iterations: pybullet solver iterations per physics step.
        workspace: placement area while training: "normal" or "big" (16x).
    """

    n_envs: int = 4
    n_steps: int = 500
    batch_size: int = 500
    n_epochs: int = 10
    lr: float = 3e-4
    lr_schedule: str = "constant"
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    ent_coef: float = 0.0
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    log_std_init: float = -1.0
    norm_reward: bool = True
    update_threads: int = 2
    rollout_threads: int = 1
    gather_max: bool = True
    pick_bf16: bool = False
    hand_action: str = "relative"
    hand_action_scale: float = 0.5
    grasp_start: str = "execute"
    grasp_press_s: float = 0.0
    grasp_press_mps: float = 0.4
    twist_origin: str = "palm"
    finger_target: str = "part_surface"
    grasp_bonus: float = 1.0
    grasp_bonus_scale: str = "progress"
    palm_weight: float = 5.0
    palm_lambda: float = -0.03
    palm_bonus: float = 1.0
    progress_gate: str = "none"
    progress_gate_floor: float = 0.0
    palm_frame: str = "task"
    completion: str = "per_step"
    completion_delta: float = 0.01
    horizon: int = 250
    solver_iterations: int = 50
    workspace: str = "normal"

    def __post_init__(self) -> None:
        ints = {"n_envs": (1, 64), "n_steps": (2, 100_000), "batch_size": (2, 1_000_000),
                "n_epochs": (1, 1000), "update_threads": (1, 64), "rollout_threads": (1, 64), "horizon": (1, 100_000),
                "solver_iterations": (1, 1000)}
        for name, (low, high) in ints.items():
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f"{name} must be an integer, got {value!r}")
            check_range(name, value, low=low, high=high)
        check_range("lr", self.lr, low=0.0, high=1.0, low_open=True)
        check_choice("lr schedule", self.lr_schedule, LR_SCHEDULES)
        check_range("gamma", self.gamma, low=0.0, high=1.0)
        check_range("gae_lambda", self.gae_lambda, low=0.0, high=1.0)
        check_range("clip_range", self.clip_range, low=0.0, low_open=True)
        check_range("ent_coef", self.ent_coef, low=0.0)
        check_range("vf_coef", self.vf_coef, low=0.0)
        check_range("max_grad_norm", self.max_grad_norm, low=0.0, low_open=True)
        check_range("log_std_init", self.log_std_init, low=-10.0, high=2.0)
        # The env's fields are checked where the env defines them.
        EnvConfig(workspace=self.workspace, **self.env_options())
        if (self.n_envs * self.n_steps) % self.batch_size:
            raise ConfigError(f"the rollout (n_envs x n_steps = {self.n_envs * self.n_steps}) must "
                              f"be a multiple of batch_size {self.batch_size}; change --n-steps or "
                              "--batch-size")

    @property
    def rollout(self) -> int:
        return self.n_envs * self.n_steps

    def env_options(self) -> dict[str, Any]:
        """The `EnvConfig` fields these settings fix (the init mode and split come per env)."""
        return {"hand_action": self.hand_action, "hand_action_scale": self.hand_action_scale,
                "grasp_start": self.grasp_start, "grasp_press_s": self.grasp_press_s,
                "grasp_press_mps": self.grasp_press_mps, "twist_origin": self.twist_origin,
                "horizon": self.horizon,
                "solver_iterations": self.solver_iterations,
                "reward": RewardConfig(finger_target=self.finger_target,
                                       grasp_bonus=self.grasp_bonus,
                                       grasp_bonus_scale=self.grasp_bonus_scale,
                                       palm_weight=self.palm_weight,
                                       palm_lambda=self.palm_lambda,
                                       palm_bonus=self.palm_bonus,
                                       progress_gate=self.progress_gate,
                                       progress_gate_floor=self.progress_gate_floor,
                                       palm_frame=self.palm_frame,
                                       completion=self.completion,
                                       completion_delta=self.completion_delta)}

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> RLSettings:
        known = {f.name for f in fields(cls)}
        # A run stored before a setting existed trained as the setting's "absent" value.
        return cls(**{**_ABSENT, **{k: v for k, v in values.items() if k in known}})

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def check_init_mode(mode: str) -> str:
    check_choice("init mode", mode, INIT_MODES)
    return mode

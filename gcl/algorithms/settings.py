"""Settings of the learning loops: ``[train]`` and its nested tables, one default per field."""

from __future__ import annotations

from dataclasses import dataclass

from gcl import config
from gcl.algorithms.executor import parse_ray_address
from gcl.config import check, setting, table
from gcl.envs import TASKS
from gcl.ioc.settings import IOCSettings
from gcl.policy.controller import InitSettings
from gcl.policy.dynamics import DynamicsPriorSettings
from gcl.policy.gps_settings import GlobalPolicySettings
from gcl.policy.optimizer import TrajOptSettings
from gcl.splits import FIXED, Split

COSTS = ("nn", "affine")
DEMO_FEATURES = ("rendered", "recorded")
WANDB_MODES = ("offline", "online")


@dataclass(frozen=True)
class LogSettings:
    """What a run logs per iteration besides history.json (``[train.log]``); none of it changes what
    is learned."""

    tensorboard: bool = setting(True, help="TensorBoard event files under RUN/tensorboard, one point per iteration")
    global_rollouts: bool = setting(True, help="score π_θ's mean on the training conditions after every iteration "
                                    "for the logs and curves (one rollout per condition; no effect on learning)")
    wandb: bool = setting(False, help="also log to Weights & Biases (files under RUN/wandb)")
    wandb_mode: str = setting("offline", choices=WANDB_MODES, help="wandb: offline (default: no network) or online")
    wandb_project: str = setting("gcl-pipeline", metavar="NAME", help="wandb project name")

    def __post_init__(self) -> None:
        check(self)


@dataclass(frozen=True)
class TrainSettings:
    """Settings of ``gcl-pipeline train``: the GCL loop (Algorithm 1; M, I, K as in paper §4, §6.1)."""

    task: str | None = setting(None, choices=TASKS, help="a built-in task (none: the one the demos name: the "
                               "task that generated them, or the robosuite env of a robomimic/robosuite file)")
    state: tuple[str, ...] = setting((), metavar="OBS,...", help="observations that make up x_t of a task built "
                                     "from the demos (KEY, or KEY@vel for its velocity; none: the env family's "
                                     "default, docs/datasets.md)")
    horizon: int | None = setting(None, low=2, high=100_000, help="T of a task built from the demos (none: the "
                                  "shortest training demo; longer ones are truncated to their first T steps)")
    state_map: tuple[str, ...] = setting((), metavar="DATASET=STATE,...", help="with --task: rename the dataset's "
                                         "state names to the task's (for demos of a built-in task recorded elsewhere)")
    cost: str = setting("nn", choices=COSTS, help="cost parameterisation: nn (Eq. 2) or affine (y_t = x_t)")
    iterations: int = setting(10, low=1, high=10_000, help="GCL iterations I")
    samples_per_iter: int = setting(5, low=1, high=10_000, help="rollouts M per condition and iteration "
                                    "(Algorithm 1, line 3)")
    ioc_steps: int = setting(100, low=1, high=1_000_000, help="cost updates K per iteration (Algorithm 1, line 5)")
    split: Split = setting(Split.TRAIN, choices=FIXED, help="train: one cost shared by the training conditions; "
                         "test (val): one IOC run per test (val) condition with every demo (the protocol of "
                         "paper Fig. 2; val for tuning)")
    conditions: list[int] | None = setting(None, low=0, metavar="C,C,...",
                                           help="condition indices to learn on (none given: the training "
                                           "conditions that have demos, or with split test every test condition)")
    cost_inputs: tuple[str, ...] = setting(("all",), metavar="NAME,...",
                                           help="what the cost sees (paper §6.2): state dimensions by name, "
                                           "differences A-B of two (eef_x-cube_x: the gripper relative to the "
                                           "cube), or all; feature points are always added")
    seed: int = setting(0, help="random seed of q_0, the samples, the cost's initial weights and the GMM")
    workers: int | None = setting(None, low=1, high=4096, help="rollout workers: this process and N - 1 "
                                  "worker processes, or Ray actors with --ray-address (none: one per core, at most "
                                  "one per condition and sample batch; 1: in this process); the results do not "
                                  "depend on it")
    ray_address: str | None = setting(None, parse=parse_ray_address, metavar="ADDR",
                                      help="run the rollout workers as Ray actors: local (a Ray started in this "
                                      "process), auto or HOST:PORT (a running cluster); needs the ray extra")
    demo_features: str = setting("recorded", choices=DEMO_FEATURES,
                                 help="with --features on a task built from robosuite demos: the demos' feature "
                                 "points from frames rendered live at their recorded MuJoCo states, by the "
                                 "samples' renderer and tracker (rendered), or from the file's own frames, the "
                                 "features stage's (recorded); a built-in task's are always recorded")
    global_policy: bool = setting(True, help="train a global neural-network policy over the controllers by "
                                  "mirror-descent guided policy search ([train.gps]); it acts on any condition")
    init: InitSettings = table(InitSettings, help="q_0")
    ioc: IOCSettings = table(IOCSettings, help="the cost learner")
    traj_opt: TrajOptSettings = table(TrajOptSettings, help="the trajectory update")
    dynamics_prior: DynamicsPriorSettings = table(DynamicsPriorSettings, help="the dynamics prior")
    gps: GlobalPolicySettings = table(GlobalPolicySettings, help="the global policy and its S-step")
    log: LogSettings = table(LogSettings, help="TensorBoard and wandb logs of the run")

    def __post_init__(self) -> None:
        check(self)
        if not self.cost_inputs:
            raise config.SettingError("cost_inputs", "give at least one state name, or all")

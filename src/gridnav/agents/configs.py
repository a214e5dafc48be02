"""The learners' settings: one frozen, validated dataclass per learner.

They live apart from the learners, which import JAX, so that the command line can list every
field as an option (with its docstring as help) without importing JAX. Each learner's module
re-exports its own (``from gridnav.agents.dqn import DQNConfig`` works as before).
"""

from __future__ import annotations

from dataclasses import dataclass

from gridnav import validation as v


@dataclass(frozen=True)
class DQNConfig:
    """Hyper-parameters of DQN (defaults tuned for the paper's protocol; see the README)."""

    hidden: tuple[int, ...] = (32, 32)
    """Widths of the Q-network's hidden layers."""
    lr: float = 5e-3
    """Adam learning rate."""
    gamma: float = 0.95
    """Discount factor, in (0, 1]."""
    buffer_size: int = 10_000
    """Replay capacity in transitions."""
    batch_size: int = 32
    """Transitions per gradient step (<= buffer_size)."""
    train_freq: int = 2
    """Env steps per gradient step."""
    learning_starts: int = 64
    """Transitions stored before the first gradient step."""
    target_update: int = 50
    """Env steps between hard copies of the online network into the target network."""
    eps_start: float = 1.0
    """Initial exploration rate."""
    eps_end: float = 0.01
    """Final exploration rate (0.01: with the bump escape a low floor no longer leaves a greedy
    bump looping for 1 / eps_end steps, and every exploring step costs collisions; see
    docs/studies/dqn-vs-sb3.md)."""
    eps_decay_steps: int = 1_000
    """Env steps of the linear decay from eps_start to eps_end."""
    loss: str = "mse"
    """`mse` (the paper's squared TD error) or `huber`."""
    double: bool = False
    """Double DQN: the online network picks a', the target network values it."""
    dueling: bool = False
    """Dueling head: Q = V + A - mean(A)."""
    init: str = "he"
    """Weight init of the Q-network: `he` (He normal hidden layers, a 1/sqrt(fan_in) normal
    output layer, zero biases) or `torch` (PyTorch's own ``nn.Linear`` draw, uniform in
    +-1/sqrt(fan_in), as Stable-Baselines3's networks start)."""
    max_grad_norm: float = 10.0
    """Global gradient-norm clip (0 = off)."""
    lr_final_fraction: float = 0.1
    """Learning rate at the end of ``lr_decay_steps`` as a fraction of ``lr`` (linear decay;
    1 keeps it constant). A smaller final step steadies the greedy policy the run ends with."""
    lr_decay_steps: int = 10_000
    """Env steps of the linear learning-rate decay."""
    eps_decay_fraction: float = 0.0
    """When > 0, epsilon decays over this fraction of the experiment's M episodes (counted in
    the episodes it has finished) instead of over ``eps_decay_steps`` env steps. An episode's
    cost in steps depends on the map (a 20x20 map's first episodes run to the time limit), so
    a schedule in env steps ends at a different point of every map's run; one in episodes ends
    at the same point of each."""
    lr_decay_fraction: float = 0.0
    """When > 0, the learning rate decays linearly to ``lr * lr_final_fraction`` over this
    fraction of the experiment's M episodes instead of over ``lr_decay_steps`` env steps, so
    with 1 every run ends on its smallest step whatever the map. A large last step lets the
    final updates flip near-tied action values, and the greedy snapshot can then loop where
    the policy it trained with did not. The dynamic scenario's second phase starts a fresh
    episode log, so both run-fraction schedules start again there."""
    q_init: float = 2.0
    """Initial bias of the Q outputs: a value above the true ones is optimistic and drives
    exploration towards untried moves (Sutton & Barto, sec. 2.6)."""
    safe: bool = False
    """Mask moves the robot senses as blocked: act (greedy and exploring) only among the moves its
    8 neighbour sensors allow and bootstrap from the best allowed move in s', so no training or
    evaluation move collides (see ``gridnav.world.masks``)."""
    bump_escape: bool = True
    """Never repeat a move felt blocked: until a move goes through, pick moves (greedy or
    exploring) among those that have not collided since the robot last moved, and bootstrap a
    bump's target from the best of them. The robot felt the bump, and a move that collided
    collides again while the robot stays where it is (map-free: no sensing of what lies
    ahead, unlike ``safe``). Without it one greedy bump repeats until an exploring move breaks
    the loop, about 1 / eps_end collisions (docs/studies/smoothness-bump-escape.md). On by
    default: it cuts the paper map's training collisions by a third (docs/studies/
    dqn-vs-sb3.md). Training only: the greedy evaluation is the network's own argmax. With
    ``safe`` it has no effect (a safe learner never bumps)."""
    count_bonus: float = 0.0
    """Map-free exploration aid: add b / sqrt(n) to the learned reward of a step into a cell the
    robot has now entered n times in this experiment (its own odometry; gridnav.agents.exploration);
    0 = off. Stored rewards include it; episode records do not."""
    n_step: int = 1
    """Transitions per TD target (1 = the paper's one-step target). n > 1 carries a reward, a
    collision penalty or a turn cost n steps back per update instead of one."""
    n_step_after_goal: bool = False
    """With n_step > 1: one-step targets until the experiment first reaches the goal, n-step
    ones from then on (the robot knows when it got there). n-step targets lean less on the
    bootstrapped values, so they wash out the optimistic start (q_init, and the shaping, which
    acts like a start value) that drives the search for the goal. The dynamic scenario's
    second phase starts a fresh episode log, so there the switch waits for that phase's first
    goal."""
    relabel: bool = False
    """With the belief potential (world.potential belief): store each transition's reward
    without its shaping term and recompute the term from the robot's current belief whenever
    the transition is sampled, so one minibatch is shaped by one potential. A stored term was
    computed from the belief of its time, which the robot has corrected since (map-free: the
    belief is the robot's own)."""
    greedy_average: float = 0.0
    """Decay d of an exponential moving average of the online network, kept beside it and
    updated after every gradient step (avg = d * avg + (1 - d) * online); with d > 0 the greedy
    policy (evaluation, the saved policy) is the average's argmax, while training acts and
    learns with the online network as before. The last updates of a run can flip a near-tie
    between two moves and leave a greedy loop that the training episodes never walked ("policy
    churn", docs/studies/suite-dqn.md); the average moves slower. 0 = off (the online network)."""

    @property
    def escapes(self) -> bool:
        """Whether the bump escape runs: ``bump_escape`` without ``safe`` (a safe learner never
        bumps, so its mask alone decides)."""
        return self.bump_escape and not self.safe

    def __post_init__(self):
        object.__setattr__(self, "hidden", v.layer_widths("hidden", self.hidden))
        v.finite("lr", self.lr, 0, 1, low_open=True)
        v.finite("gamma", self.gamma, 0, 1, low_open=True)
        v.positive_int("buffer_size", self.buffer_size, 10_000_000)
        v.positive_int("batch_size", self.batch_size)
        if self.batch_size > self.buffer_size:
            raise ValueError(
                f"batch_size: got {self.batch_size}, allowed at most buffer_size "
                f"({self.buffer_size})"
            )
        v.positive_int("train_freq", self.train_freq)
        v.nonnegative_int("learning_starts", self.learning_starts)
        v.positive_int("target_update", self.target_update)
        v.finite("eps_start", self.eps_start, 0, 1)
        v.finite("eps_end", self.eps_end, 0, 1)
        v.positive_int("eps_decay_steps", self.eps_decay_steps)
        v.choice("loss", self.loss, ("mse", "huber"))
        v.choice("init", self.init, ("he", "torch"))
        for name in ("double", "dueling", "safe", "bump_escape", "relabel", "n_step_after_goal"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: got {getattr(self, name)!r}, allowed true or false")
        v.finite("max_grad_norm", self.max_grad_norm, 0)
        v.finite("lr_final_fraction", self.lr_final_fraction, 0, 1, low_open=True)
        v.positive_int("lr_decay_steps", self.lr_decay_steps)
        v.finite("eps_decay_fraction", self.eps_decay_fraction, 0, 1)
        v.finite("lr_decay_fraction", self.lr_decay_fraction, 0, 1)
        v.finite("q_init", self.q_init)
        v.finite("count_bonus", self.count_bonus, 0, 10)
        v.finite("greedy_average", self.greedy_average, 0, 1, high_open=True)
        v.positive_int("n_step", self.n_step, 100)
        if self.n_step_after_goal and self.n_step == 1:
            raise ValueError(
                "n_step_after_goal: got true with n_step 1, allowed only with n_step > 1"
            )


@dataclass(frozen=True)
class SafeDQNConfig(DQNConfig):
    """DQNConfig with the sensing mask on: the "DQN+mask" method."""

    safe: bool = True
    """Mask moves the robot senses as blocked (on for this method)."""


@dataclass(frozen=True)
class PPOConfig:
    """Hyper-parameters of PPO (defaults tuned for the paper's protocol; see the README)."""

    hidden: tuple[int, ...] = (64, 64)
    """Widths of the hidden layers of the actor and of the critic (separate networks)."""
    lr: float = 2e-3
    """Adam learning rate."""
    gamma: float = 0.99
    """Discount factor, in (0, 1]."""
    gae_lambda: float = 0.9
    """GAE(lambda) trace parameter, in [0, 1]."""
    n_steps: int = 128
    """Env steps per rollout."""
    epochs: int = 8
    """Passes over each rollout."""
    minibatches: int = 2
    """Minibatches per pass (must divide n_steps)."""
    clip_eps: float = 0.2
    """Clip threshold epsilon of the surrogate, > 0."""
    vf_coef: float = 0.5
    """Weight of the value loss."""
    ent_coef: float = 0.01
    """Weight of the entropy bonus."""
    max_grad_norm: float = 0.5
    """Global gradient-norm clip (0 = off)."""
    normalize_advantages: bool = False
    """Normalise advantages to zero mean, unit variance per minibatch."""
    safe: bool = False
    """Mask moves the robot senses as blocked: the policy gives probability 0 to every move its
    8 neighbour sensors report as blocked, so no training or evaluation move collides (see
    ``gridnav.world.masks``)."""
    bump_escape: bool = True
    """Never repeat a move felt blocked: until a move goes through, the moves that collided
    since the robot last moved get probability 0 (acting and in the update's log-probabilities,
    like ``safe``'s mask). The robot felt the bump, and a move that collided collides again
    while the robot stays where it is (map-free: no sensing of what lies ahead). On by default
    (docs/studies/dqn-vs-sb3.md). Training only: the greedy evaluation is the policy's own most
    probable move. With ``safe`` it has no effect (a safe learner never bumps)."""
    lr_final_fraction: float = 1.0
    """Step size at the last episode as a fraction of ``lr``: the Adam step is scaled linearly
    from 1 to this fraction as the experiment's episodes finish (1 keeps it constant; PPO's
    usual annealing, by episodes since the protocol fixes episodes, not steps)."""
    count_bonus: float = 0.0
    """Map-free exploration aid: add b / sqrt(n) to the learned reward of a step into a cell the
    robot has now entered n times in this experiment (its own odometry; gridnav.agents.exploration);
    0 = off. Episode records report the world's reward alone."""

    @property
    def escapes(self) -> bool:
        """Whether the bump escape runs: ``bump_escape`` without ``safe`` (a safe learner never
        bumps, so its mask alone decides)."""
        return self.bump_escape and not self.safe

    def __post_init__(self):
        object.__setattr__(self, "hidden", v.layer_widths("hidden", self.hidden))
        v.finite("lr", self.lr, 0, 1, low_open=True)
        v.finite("gamma", self.gamma, 0, 1, low_open=True)
        v.finite("gae_lambda", self.gae_lambda, 0, 1)
        v.positive_int("n_steps", self.n_steps, 1_000_000)
        v.positive_int("epochs", self.epochs, 1000)
        v.positive_int("minibatches", self.minibatches)
        if self.n_steps % self.minibatches:
            raise ValueError(
                f"minibatches: got {self.minibatches}, allowed a divisor of n_steps "
                f"({self.n_steps})"
            )
        v.finite("clip_eps", self.clip_eps, 0, low_open=True)
        v.finite("vf_coef", self.vf_coef, 0)
        v.finite("ent_coef", self.ent_coef, 0)
        v.finite("max_grad_norm", self.max_grad_norm, 0)
        v.finite("count_bonus", self.count_bonus, 0, 10)
        v.finite("lr_final_fraction", self.lr_final_fraction, 0, 1)
        for name in ("normalize_advantages", "safe", "bump_escape"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: got {getattr(self, name)!r}, allowed true or false")


@dataclass(frozen=True)
class SafePPOConfig(PPOConfig):
    """PPOConfig with the sensing mask on: the "PPO+mask" method."""

    safe: bool = True
    """Mask moves the robot senses as blocked (on for this method)."""


@dataclass(frozen=True)
class QLearningConfig:
    """Hyper-parameters of tabular Q-learning."""

    alpha: float = 0.5
    """Step size, in (0, 1]."""
    gamma: float = 0.95
    """Discount factor, in (0, 1]."""
    eps_start: float = 1.0
    """Initial exploration rate."""
    eps_end: float = 0.05
    """Final exploration rate."""
    eps_decay_steps: int = 3_000
    """Env steps of the linear decay from eps_start to eps_end."""
    q_init: float = 5.0
    """Initial value of every table entry."""

    def __post_init__(self):
        v.finite("alpha", self.alpha, 0, 1, low_open=True)
        v.finite("gamma", self.gamma, 0, 1, low_open=True)
        v.finite("eps_start", self.eps_start, 0, 1)
        v.finite("eps_end", self.eps_end, 0, 1)
        v.positive_int("eps_decay_steps", self.eps_decay_steps)
        v.finite("q_init", self.q_init)


@dataclass(frozen=True)
class RandomConfig:
    """The random policy has no settings."""

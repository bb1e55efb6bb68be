"""Transition storage: the replay buffer D (a ring) and the whole sample set D* (grows, capped)."""

import numpy as np

FIELDS = ("obs", "actions", "rewards", "next_obs", "terminated", "episode_end", "next_values")


class ReplayBuffer:
    """A ring buffer of transitions (s, a, r, s', terminated) held as NumPy arrays.

    ``next_values`` holds Q_hat(s', pi(s')) when stage 2 labels a transition as it is collected;
    ``episode_end`` is 1 where the episode ended at that transition (terminated or truncated).

    With ``capacity=None`` it keeps every transition (D*, the paper's whole data set), growing
    its arrays by doubling.
    """

    def __init__(self, obs_dim, action_dim, capacity=None):
        self.obs_dim, self.action_dim, self.capacity = int(obs_dim), int(action_dim), capacity
        size = 1024 if capacity is None else int(capacity)
        self._data = self._empty(size)
        self.size = 0
        self._next = 0

    def _empty(self, size):
        return {
            "obs": np.zeros((size, self.obs_dim), dtype=np.float32),
            "actions": np.zeros((size, self.action_dim), dtype=np.float32),
            "rewards": np.zeros(size, dtype=np.float32),
            "next_obs": np.zeros((size, self.obs_dim), dtype=np.float32),
            "terminated": np.zeros(size, dtype=np.float32),
            "episode_end": np.zeros(size, dtype=np.float32),
            "next_values": np.zeros(size, dtype=np.float32),
        }

    def __len__(self):
        return self.size

    def add(self, obs, action, reward, next_obs, terminated, episode_end=False, next_value=0.0):
        if self.capacity is None and self.size == len(self._data["obs"]):
            grown = self._empty(2 * self.size)
            for name, array in self._data.items():
                grown[name][: self.size] = array
            self._data = grown
        i = self._next
        self._data["obs"][i] = obs
        self._data["actions"][i] = action
        self._data["rewards"][i] = reward
        self._data["next_obs"][i] = next_obs
        self._data["terminated"][i] = terminated
        self._data["episode_end"][i] = episode_end
        self._data["next_values"][i] = next_value
        self.size = self.size + 1 if self.capacity is None else min(self.size + 1, self.capacity)
        self._next = i + 1 if self.capacity is None else (i + 1) % self.capacity

    def sample(self, batch_size, rng):
        """A batch of ``batch_size`` transitions drawn uniformly with ``rng`` (a Generator)."""
        idx = rng.integers(0, self.size, size=batch_size)
        return {name: array[idx] for name, array in self._data.items()}

    def arrays(self):
        """Every stored transition, oldest first for an unwrapped buffer (views, not copies)."""
        return {name: array[: self.size] for name, array in self._data.items()}

    def clear(self):
        self.size = 0
        self._next = 0

    def state_dict(self):
        return {"size": self.size, "next": self._next, "capacity": self.capacity,
                **{name: array[: len(self._data["obs"]) if self.capacity else self.size].copy()
                   for name, array in self._data.items()}}

    def load_state_dict(self, state):
        if state["obs"].shape[1] != self.obs_dim or state["actions"].shape[1] != self.action_dim:
            raise ValueError("the stored buffer's observation or action width does not match")
        self.capacity, self.size, self._next = state["capacity"], state["size"], state["next"]
        size = max(1024, len(state["obs"])) if self.capacity is None else self.capacity
        self._data = self._empty(size)
        self.episode_ends_known = "episode_end" in state   # older checkpoints did not store them
        for name in FIELDS:
            if name in state:
                self._data[name][: len(state[name])] = state[name]


def discounted_returns(rewards, terminated, episode_end, bootstrap, gamma):
    """The discounted return from each transition of consecutive episodes to its episode's end:
    G_t = r_t + gamma G_{t+1} within an episode; at an end, 0 after a termination and
    ``bootstrap`` (a value of s') after a time limit, as after the last, unfinished transition."""
    returns = np.empty(len(rewards), dtype=np.float64)
    ahead = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        if terminated[t]:
            ahead = 0.0
        elif episode_end[t] or t == len(rewards) - 1:
            ahead = float(bootstrap[t])
        ahead = float(rewards[t]) + gamma * ahead
        returns[t] = ahead
    return returns

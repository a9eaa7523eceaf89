"""The VecEnv plumbing shared by the agents' training envs: each is a stable-baselines3 VecEnv over
one ReachCore of B arms, whose attributes and methods are its own for every index."""

from __future__ import annotations


class CoreVecEnvMethods:
    """VecEnv's attribute, method and wrapper queries for an env whose B sub-envs are one object
    (mixed in before VecEnv, so these are the concrete methods); ``core`` is its ReachCore."""

    def close(self):
        self.core.close()

    def get_attr(self, attr_name, indices=None):
        return [getattr(self, attr_name)] * len(self._ix(indices))

    def set_attr(self, attr_name, value, indices=None):
        setattr(self, attr_name, value)

    def env_method(self, method_name, *args, indices=None, **kwargs):
        return [getattr(self, method_name)(*args, **kwargs)] * len(self._ix(indices))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(self._ix(indices))

    def _ix(self, indices):
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)

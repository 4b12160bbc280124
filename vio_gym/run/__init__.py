"""Running estimators through environments: one episode, scored."""

from vio_gym.run.episode import EpisodeResult, run_episode, score

__all__ = ["EpisodeResult", "run_episode", "score"]

"""Running estimators through environments: one episode, scored."""

from vio_gym.run.episode import EpisodeResult, run_episode, score
from vio_gym.run.realtime import RealTime

__all__ = ["EpisodeResult", "RealTime", "run_episode", "score"]

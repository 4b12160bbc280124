"""Feature database: the observations of each tracked feature in the clones of the window."""

from __future__ import annotations

import numpy as np
from vio_gym_adapters.frontend import FrameFeatures
from vio_gym_adapters.msckf.updater import FeatureTrack


class FeatureDatabase:
    """Per feature id, the list of ``(frame, xy0, xy1 | None)`` observations."""

    def __init__(self) -> None:
        self._obs: dict[int, list[tuple[int, np.ndarray, np.ndarray | None]]] = {}

    def __len__(self) -> int:
        return len(self._obs)

    def clear(self) -> None:
        self._obs.clear()

    def add(self, frame: int, feats: FrameFeatures) -> None:
        for j, fid in enumerate(feats.ids.tolist()):
            xy1 = feats.xy1[j] if feats.stereo[j] else None
            self._obs.setdefault(fid, []).append((frame, feats.xy0[j], xy1))

    def lost(self, visible_ids: np.ndarray) -> list[int]:
        """Ids in the database that are not visible any more."""
        vis = set(visible_ids.tolist())
        return [i for i in self._obs if i not in vis]

    def seen_in(self, frame: int) -> list[int]:
        return [i for i, obs in self._obs.items() if any(o[0] == frame for o in obs)]

    def n_frames(self, fid: int) -> int:
        return len(self._obs[fid])

    def track(self, fid: int) -> FeatureTrack:
        frames, cams, z = [], [], []
        for frame, xy0, xy1 in self._obs[fid]:
            frames.append(frame)
            cams.append(0)
            z.append(xy0)
            if xy1 is not None:
                frames.append(frame)
                cams.append(1)
                z.append(xy1)
        return FeatureTrack(fid, np.array(frames), np.array(cams), np.array(z))

    def remove(self, fid: int) -> None:
        self._obs.pop(fid, None)

    def drop_frame(self, frame: int) -> None:
        """Forget the observations made in ``frame`` (a marginalised clone)."""
        empty = []
        for fid, obs in self._obs.items():
            obs[:] = [o for o in obs if o[0] != frame]
            if not obs:
                empty.append(fid)
        for fid in empty:
            del self._obs[fid]

"""ORB-SLAM3's vocabulary moved to :mod:`vio_gym_adapters.orbslam3.vocabulary` (it belongs
with the ORB-SLAM3 adapter). This name stays for code that imported it from here: it *is*
that module (one module object, so a patch through either name reaches both)."""

import sys

from vio_gym_adapters.orbslam3 import vocabulary as _vocabulary

sys.modules[__name__] = _vocabulary

"""One BLAS thread per helilab process, set before numpy loads its OpenBLAS.

numpy and scipy ship OpenBLAS, which starts a thread per core; after every call those threads spin,
waiting for the next one (a core each, for milliseconds), which doubled the CPU of a ``fleet run`` and
competes with the realtime loop of a rig and with the other worker of a two-worker sweep. helilab's
matrices are small (a design's augmented system, a few hundred states at most), so one thread loses
nothing; Dask does the same for its workers (``distributed.nanny.pre-spawn-environ``). A value the
user set (``OPENBLAS_NUM_THREADS=2 fleet ...``) wins; a process that imported numpy before helilab keeps
its own pool. Child processes (rigs, agents, sweep workers) inherit the setting.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

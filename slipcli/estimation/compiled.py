"""`compiled`: the estimator's loops compiled by numba, cached on disk where possible.

numba keeps compiled code next to the module (`__pycache__`) or in the user's cache
directory (`NUMBA_CACHE_DIR` chooses another). A read-only install whose user has no
writable home (a locked-down container) has neither: numba then refuses `cache=True` with a
RuntimeError at import, so the loops are compiled without a disk cache instead, once per
process (about 2 s) rather than not at all.

numba checks a cached loop against its own source file only: a compiled function it calls
from another module is built into the cached code. Editing `iso.vo_shares` left
`sre._integrate`'s cache in use (the same figures) until sre.py changed or its cache files
(`__pycache__/sre.*.nbi`, `.nbc`) were removed. Constants the loops need are therefore passed
in at run time (`sre.KernelParams`), so that changing one takes effect.
"""

from __future__ import annotations

from collections.abc import Callable

from numba import njit


def compiled(func: Callable) -> Callable:
    """`numba.njit(nogil=True)` of `func`, with the disk cache when numba has a writable place
    for it.

    nogil: the two wheels' loops run on two threads at once.
    """
    try:
        return njit(cache=True, nogil=True)(func)
    except RuntimeError:  # "cannot cache function ...: no locator available"
        return njit(nogil=True)(func)

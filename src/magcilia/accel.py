"""The one boundary of compiled code in magcilia, and its switch.

Every compiled kernel of the package is an ordinary Python function over numpy arrays
(loops, scalars, ``np.empty``), decorated with :func:`kernel`. The decorator hands it to
numba's ``njit`` (compiled on first call, cached on disk, without the interpreter lock so
that the coupled step's fluid thread runs beside the main thread). With the environment
variable ``MAGCILIA_JIT=0`` at import time the decorator returns the function unchanged:
the same code then runs in the interpreter, much slower, which is what a debugger or a
coverage tool needs. Nothing else in the package refers to numba.

The kernels and the reason each is kept are listed in the performance page of the
documentation; each is tested against a plain numpy form kept in ``tests/``.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import TypeVar

F = TypeVar("F", bound=Callable)

#: Whether :func:`kernel` compiles (``MAGCILIA_JIT`` unset or not ``"0"``).
ENABLED: bool = os.environ.get("MAGCILIA_JIT", "1").strip() != "0"


def kernel(func: F | None = None, *, inline: bool = False) -> F | Callable[[F], F]:
    """Compile ``func`` with numba (``nogil``, cached), or return it as it is when
    :data:`ENABLED` is false. ``inline``: numba inlines the kernel into its callers
    (for a small kernel called from an inner loop)."""

    def wrap(f: F) -> F:
        if not ENABLED:
            return f
        import numba

        return numba.njit(cache=True, nogil=True, inline="always" if inline else "never")(f)

    return wrap if func is None else wrap(func)

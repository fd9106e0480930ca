"""Progress bars for long host-side loops (chunked batches, rollouts, benchmarks).

Only Python loops that run jitted chunks one after another show progress; nothing here is
called inside ``jit``. `tqdm <https://tqdm.github.io>`_ is an optional extra
(``pip install jaxabc[progress]``), imported only when a bar is asked for.
"""

from __future__ import annotations


class _Silent:
    """A do-nothing stand-in with the small part of tqdm's interface that jaxabc uses."""

    def update(self, n: int = 1) -> None:
        del n

    def set_postfix_str(self, s: str = "", refresh: bool = True) -> None:
        del s, refresh

    def close(self) -> None:
        pass

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def bar(total: int, *, enabled: bool, desc: str | None = None, unit: str = "it"):
    """A context-managed progress bar over ``total`` units, or a silent one.

    Args:
      total: number of units the loop will report with ``update``.
      enabled: show a bar (needs tqdm); ``False`` returns a silent stand-in.
      desc: label shown before the bar.
      unit: name of one unit (``"scene"``, ``"rollout"``).

    Returns:
      An object with ``update(n)``, ``set_postfix_str(s)`` and ``close()``, usable in ``with``.

    Examples:
      >>> from jaxabc import progress
      >>> with progress.bar(3, enabled=False) as p:
      ...     for _ in range(3):
      ...         p.update(1)
    """
    if not isinstance(enabled, bool):
        raise TypeError(f"progress: expected True or False, got {enabled!r}")
    if not enabled:
        return _Silent()
    try:
        from tqdm.auto import tqdm
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("progress=True needs tqdm: pip install 'jaxabc[progress]'") from e
    return tqdm(total=int(total), desc=desc, unit=unit, leave=False, dynamic_ncols=True)

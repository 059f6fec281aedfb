"""The Dask scheduler argument of :func:`edgeparts.parallel.run_tasks`, checked early.

:func:`check_scheduler` accepts ``tcp://HOST:PORT``, ``HOST:PORT``, ``tls://HOST:PORT`` and
scheduler files (``PATH.json``) and returns the normalised address, without contacting the
scheduler.
"""

from __future__ import annotations

import json
import os
import re
from pathlib import Path

from edgeparts.errors import InputError

__all__ = ["check_scheduler"]

_HOST = r"\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9](?:[A-Za-z0-9._-]*[A-Za-z0-9])?"
_ADDRESS = re.compile(rf"(?:(?P<protocol>tcp|tls)://)?(?P<host>{_HOST}):(?P<port>\d{{1,5}})\Z")
_START_SCHEDULER = (
    "start one with `dask scheduler` (older Dask: `dask-scheduler`) and workers with "
    "`dask worker tcp://HOST:8786`"
)
_FORMS = "a scheduler file (PATH.json), tls://HOST:PORT, tcp://HOST:PORT or HOST:PORT"
# What a tls:// client needs from Dask's configuration (distributed.security.Security).
_TLS_KEYS = ("distributed.comm.tls.ca-file", "distributed.comm.tls.client.cert")


def check_scheduler(scheduler: object) -> str | None:
    """Validate a Dask scheduler given to :func:`run_tasks` and return its address.

    Call it where arguments are parsed, so that a bad address fails before any work; it
    does not contact the scheduler (:func:`run_tasks` does, within its ``connect_timeout``).

    Parameters
    ----------
    scheduler : str, os.PathLike, distributed.Client or None
        One of

        - ``"tcp://HOST:PORT"`` or ``"HOST:PORT"`` (plain TCP; IPv6 hosts in brackets);
        - ``"tls://HOST:PORT"``: TLS, with the security settings taken from Dask's
          configuration, as every Dask client does: ``distributed.comm.tls.ca-file``,
          ``distributed.comm.tls.client.cert`` and ``.key`` (in ``~/.config/dask/*.yaml``
          or ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``-style environment variables);
        - a scheduler file: a path ending in ``.json`` (or any ``os.PathLike``), as written
          by ``dask scheduler --scheduler-file PATH``; its ``"address"`` is used (tcp:// or
          tls://, as above). It must exist already: start the scheduler first;
        - a connected :class:`distributed.Client` (returns None), or None (returns None).

    Returns
    -------
    str or None
        The normalised address, ``"tcp://HOST:PORT"`` or ``"tls://HOST:PORT"``.

    Raises
    ------
    InputError
        Anything else: a malformed address, a port outside [1, 65535], another protocol, a
        scheduler file that is missing or holds no address, or tls:// without the TLS
        settings in Dask's configuration.
    """
    if scheduler is None:
        return None
    if isinstance(scheduler, os.PathLike) or (
        isinstance(scheduler, str) and scheduler.strip().lower().endswith(".json")
    ):
        return _scheduler_file_address(Path(os.fspath(scheduler)))
    if isinstance(scheduler, str):
        return _parse_address(scheduler, f"got {scheduler!r}")
    from distributed import Client

    if isinstance(scheduler, Client):
        return None
    msg = (
        f"Expected the Dask scheduler as an address string (tcp://HOST:PORT, tls://HOST:PORT), "
        f"a scheduler file path, or a distributed.Client, got {type(scheduler).__name__}."
    )
    raise InputError(msg)


def _parse_address(text: str, got: str) -> str:
    match = _ADDRESS.match(text.strip())
    if match is None or not 1 <= int(match["port"]) <= 65535:
        msg = f"Expected the Dask scheduler as {_FORMS}, {got}; {_START_SCHEDULER}."
        raise InputError(msg)
    protocol = match["protocol"] or "tcp"
    if protocol == "tls":
        import dask.config

        missing = [key for key in _TLS_KEYS if not dask.config.get(key, None)]
        if missing:
            msg = (
                f"The Dask scheduler {text.strip()} uses TLS, but Dask's configuration has no "
                f"{' and no '.join(missing)}; set them (and distributed.comm.tls.client.key) "
                "in ~/.config/dask/distributed.yaml or DASK_DISTRIBUTED__COMM__TLS__... "
                "environment variables."
            )
            raise InputError(msg)
    return f"{protocol}://{match['host']}:{int(match['port'])}"


def _scheduler_file_address(path: Path) -> str:
    start = f"start the scheduler with `dask scheduler --scheduler-file {path}` first"
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        msg = f"Dask scheduler file {path}: no such file; {start}."
        raise InputError(msg) from None
    except OSError as err:
        msg = f"Cannot read the Dask scheduler file {path}: {err.strerror or err}."
        raise InputError(msg) from err
    try:
        identity = json.loads(text)
    except ValueError as err:
        msg = f"Dask scheduler file {path} is not JSON ({err}); {start}."
        raise InputError(msg) from err
    address = identity.get("address") if isinstance(identity, dict) else None
    if not isinstance(address, str):
        msg = f'Dask scheduler file {path} has no "address" string; {start}.'
        raise InputError(msg)
    return _parse_address(address, f"got {address!r} in the scheduler file {path}")

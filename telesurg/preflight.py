"""What a command checks before it imports anything heavy (SB3, torch, Optuna, Ray):
the study's storage URL (``telesurg tune``) and the Ray cluster's address and Ray
itself (``tune`` and ``leaderboard``). Each failure is one ``ValueError`` that names
the flag and what would work, in well under a second, before any trial, cell or file
exists.
"""

from __future__ import annotations

import importlib.util
import os
import socket
from pathlib import Path

__all__ = ["DRIVER_PACKAGES", "check_ray", "check_ray_address", "check_storage"]

#: The pip package of each database driver module SQLAlchemy imports, where the two
#: names differ (the error names the package to install).
DRIVER_PACKAGES = {
    "psycopg2": "psycopg2-binary",
    "psycopg": "psycopg[binary]",
    "MySQLdb": "mysqlclient",
    "pymysql": "PyMySQL",
    "mysql": "mysql-connector-python",
    "cx_Oracle": "cx-Oracle",
    "oracledb": "oracledb",
    "pyodbc": "pyodbc",
    "pymssql": "pymssql",
}

#: Seconds to wait for a Ray head to answer (Ray itself retries for minutes, logging a
#: warning every few seconds).
RAY_CONNECT_TIMEOUT_S = 3.0


def check_storage(storage: str) -> None:
    """Fail now on a storage URL that cannot work: not a URL, in memory (nothing kept),
    ``sqlite:///PATH`` in a folder that does not exist or cannot be written, or onto a
    file that is not an SQLite database, or a server database whose driver is not
    installed (named, with its pip package)."""
    if not isinstance(storage, str) or "://" not in storage:
        raise ValueError(
            f"--storage must be a database URL such as sqlite:///study.db, got {storage!r}"
        )
    if storage in ("sqlite://", "sqlite:///:memory:") or storage.startswith("sqlite:///:memory:"):
        # An in-memory study is gone when the command ends: re-running could not
        # continue it (the study is meant to outlive one run).
        raise ValueError(
            f"--storage {storage}: an in-memory database keeps nothing; give a file, e.g. "
            "sqlite:///runs/tune.db"
        )
    if storage.startswith("sqlite:///"):
        _check_sqlite(storage)
    else:
        _check_driver(storage)


def _check_sqlite(storage: str) -> None:
    path = Path(storage[len("sqlite:///") :].split("?", 1)[0])
    if path.is_dir():
        raise ValueError(f"--storage {storage}: {path} is a folder, not a database file")
    parent = path.parent if str(path.parent) else Path(".")
    if not parent.is_dir():
        raise ValueError(f"--storage {storage}: folder {parent} does not exist")
    if not os.access(parent, os.W_OK) or (path.exists() and not os.access(path, os.W_OK)):
        raise ValueError(f"--storage {storage}: {path} is not writable")
    if path.exists():
        # An existing file must be an SQLite database (read only: nothing written).
        import sqlite3

        try:
            with sqlite3.connect(f"file:{path}?mode=ro", uri=True) as db:
                db.execute("SELECT name FROM sqlite_master LIMIT 1").fetchall()
        except sqlite3.Error as err:
            raise ValueError(
                f"--storage {storage}: {path} is not an SQLite database ({err})"
            ) from None
    else:
        # The folder's permission bits do not say whether a file can be made there
        # (root may write anywhere but in /proc): make one, and remove it again.
        try:
            fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
        except OSError as err:
            why = err.strerror
            raise ValueError(f"--storage {storage}: cannot create {path} ({why})") from None
        os.close(fd)
        path.unlink()


def _check_driver(storage: str) -> None:
    """The URL's dialect is one SQLAlchemy knows and its driver module imports."""
    try:
        from sqlalchemy.engine import make_url
        from sqlalchemy.exc import ArgumentError, NoSuchModuleError
    except ImportError:
        from importlib.util import find_spec

        if find_spec("optuna") is None:  # the cause, not its missing dependency
            raise ValueError(
                "Optuna is not installed: pip install optuna sb3-contrib (the 'tune' extra)"
            ) from None
        raise ValueError("Optuna's storage needs SQLAlchemy: pip install sqlalchemy") from None
    try:
        url = make_url(storage)
        dialect = url.get_dialect()
    except (ArgumentError, NoSuchModuleError, ValueError) as err:
        raise ValueError(
            f"--storage {storage}: not a database URL SQLAlchemy can open ({err})"
        ) from None
    try:
        dialect.import_dbapi()
    except ImportError as err:
        module = err.name or str(err)
        package = DRIVER_PACKAGES.get(module, module)
        raise ValueError(
            f"--storage {storage}: its database driver {module!r} ({url.drivername}) is not "
            f"installed: pip install {package}"
        ) from None


def check_ray_address(address: str | None) -> None:
    """Fail now on a Ray address nothing answers at: ``HOST:PORT`` or
    ``ray://HOST:PORT`` is tried with a TCP connection (``RAY_CONNECT_TIMEOUT_S``);
    ``local`` (start one here), ``auto`` (Ray finds it) and None are left to Ray."""
    if address is None or address in ("local", "auto"):
        return
    if not isinstance(address, str) or not address.strip():
        raise ValueError(f"--ray-address must be local, auto or HOST:PORT, got {address!r}")
    hostport = address[len("ray://") :] if address.startswith("ray://") else address
    host, sep, port_s = hostport.rpartition(":")
    if not sep or not host or not port_s.isdigit() or not 1 <= int(port_s) <= 65535:
        raise ValueError(
            f"--ray-address {address}: expected local, auto, HOST:PORT or ray://HOST:PORT "
            "with a port in [1, 65535]"
        )
    try:
        with socket.create_connection((host.strip("[]"), int(port_s)), RAY_CONNECT_TIMEOUT_S):
            pass
    except OSError as err:
        why = err.strerror or type(err).__name__
        raise ValueError(
            f"--ray-address {address}: no Ray head answers at {host}:{port_s} ({why}); start "
            "one with `ray start --head`, or give --ray-address local"
        ) from None


def check_ray(address: str | None) -> None:
    """With a Ray address: Ray is installed (found, not imported: that takes seconds)
    and the address can answer (:func:`check_ray_address`)."""
    if address is None:
        return
    if importlib.util.find_spec("ray") is None:
        raise ValueError(
            f"--ray-address {address} needs Ray, which is not installed: pip install ray "
            "(the 'ray' extra)"
        )
    check_ray_address(address)

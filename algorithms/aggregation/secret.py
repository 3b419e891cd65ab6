"""Where the rendezvous secret comes from: a file or an environment variable, never the config file.

The configuration may name the file (``secret_file``) or the variable (``secret_env``), not hold the
secret: a config is shared, logged and committed. A file's bytes are the secret (one trailing newline
dropped); a variable's value is taken as UTF-8 text.
"""

from __future__ import annotations

import os
from pathlib import Path

DEFAULT_ENV = "HAIL_AGGREGATION_SECRET"
MIN_SECRET_BYTES = 16  # 128 bits: no search over the key space


class SecretUnavailable(ValueError):
    pass


def load_secret(secret_file: str | None = None, secret_env: str = DEFAULT_ENV) -> bytes:
    """The secret from ``secret_file`` if given, else from the variable ``secret_env``."""
    if secret_file is not None:
        try:
            data = Path(secret_file).expanduser().read_bytes()
        except OSError as exc:
            raise SecretUnavailable(f"cannot read the rendezvous secret file {secret_file}: "
                                    f"{exc.strerror or exc}") from None
        if data.endswith(b"\n"):
            data = data[:-1]
        source = f"file {secret_file}"
    else:
        value = os.environ.get(secret_env)
        if value is None:
            raise SecretUnavailable(f"no rendezvous secret: set the environment variable {secret_env} or "
                                    "give algorithm.params.secret_file")
        data = value.encode()
        source = f"variable {secret_env}"
    if len(data) < MIN_SECRET_BYTES:
        raise SecretUnavailable(f"the rendezvous secret in {source} is {len(data)} bytes "
                                f"(expected at least {MIN_SECRET_BYTES})")
    return data

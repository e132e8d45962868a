"""The security of the link to a running Dask scheduler (--scheduler, --tls-ca/--tls-cert/--tls-key).

A scheduler runs whatever function a client sends it, so a tcp:// scheduler on a reachable
interface lets anyone run code on its workers. A tls:// address uses Dask's own mutual TLS
(distributed.security.Security): the client shows a certificate signed by the cluster's CA and
checks the scheduler's against the same CA. The certificate files come from the flags or, each
one the flags leave out, from Dask's config (distributed.comm.tls.ca-file, .client.cert,
.client.key: distributed.yaml or DASK_DISTRIBUTED__COMM__TLS__CA_FILE and the like). They are
checked here, before anything runs, so that a bad one is one line, not a failure hours later.
"""

from __future__ import annotations

import ipaddress
import sys
from pathlib import Path
from typing import Any

from model.cli import UsageError

# (flag, Dask config key, Security keyword) of each file the client needs
_FILES = (
    ("--tls-ca", "distributed.comm.tls.ca-file", "tls_ca_file"),
    ("--tls-cert", "distributed.comm.tls.client.cert", "tls_client_cert"),
    ("--tls-key", "distributed.comm.tls.client.key", "tls_client_key"),
)


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:  # a host name
        return False


def scheduler_settings(
    scheduler: str | None, ca: Path | None, cert: Path | None, key: Path | None
) -> dict[str, Any]:
    """The Dask config under which a client reaches `scheduler` (empty for none or tcp://).

    Raises UsageError for TLS flags without a tls:// address, a tls:// address without a CA and a
    certificate, or a file that cannot be read or is no PEM certificate/key; warns once on stderr
    for a tcp:// scheduler on another host."""
    flags = (ca, cert, key)
    if scheduler is None or not scheduler.startswith("tls://"):
        if any(flags):
            raise UsageError(
                f"--tls-ca/--tls-cert/--tls-key are for a tls:// --scheduler, got {scheduler or 'none'}"
            )
        if scheduler is not None:
            _warn_if_open(scheduler)
        return {}
    import dask

    settings: dict[str, Any] = {"distributed.comm.require-encryption": True}
    security: dict[str, str] = {}
    sources: list[str] = []  # "FLAG PATH" or "CONFIG-KEY PATH", for the messages
    for (flag, config_key, keyword), given in zip(_FILES, flags, strict=True):
        value = str(given) if given is not None else dask.config.get(config_key, None)
        if value is None:
            continue
        source = flag if given is not None else config_key
        # Dask's config may hold the PEM text itself; a path must be a readable file
        if "\n" not in value:
            try:
                Path(value).read_bytes()
            except OSError as exc:
                raise UsageError(f"{source}: cannot read {value}: {exc.strerror or exc}") from None
            sources.append(f"{source} {value}")
        settings[config_key] = value
        security[keyword] = value
    missing = [flag for flag, _, keyword in _FILES[:2] if keyword not in security]
    if missing:
        key_note = " (and --tls-key unless the key is in that file)" if "--tls-cert" in missing else ""
        raise UsageError(
            f"--scheduler {scheduler} needs {' and '.join(missing)}{key_note}, or Dask's "
            "distributed.comm.tls config (experiments/README.md)"
        )
    _check_pem(security, sources)
    return settings


def _check_pem(security: dict[str, str], sources: list[str]) -> None:
    import ssl

    from distributed.security import Security

    try:
        Security(require_encryption=True, **security).get_connection_args("client")
    except ssl.SSLError as exc:
        raise UsageError(f"not a PEM CA, certificate and its key ({', '.join(sources)}): {exc}") from None


def _warn_if_open(scheduler: str) -> None:
    from distributed.comm.addressing import parse_address, parse_host_port

    try:
        scheme, location = parse_address(scheduler)
        host = parse_host_port(location)[0]
    except ValueError:  # Dask's own error says what is wrong when it connects
        return
    if scheme != "tcp":
        return
    if not _is_loopback(host):
        print(
            f"warning: {scheduler} is unencrypted and unauthenticated: anyone who reaches it runs code "
            "on its workers; use tls:// (experiments/README.md)",
            file=sys.stderr,
        )

"""`camnet certs init|issue|revoke|config|list`: a network's CA, its nodes' certificates, their revocation and
the Zenoh configs of an enrolled deployment (docs/security.md)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from camnet.errors import MissingPackageError

NAME = "certs"
app = typer.Typer(help="A network's CA and its nodes' certificates: mutual TLS and access control on Zenoh "
                  "(docs/security.md).", no_args_is_help=True)

DirOption = Annotated[Path, typer.Option("--dir", "-d", help="The network's enrolment directory (network.json, "
                                         "ca.key, certificates, configs).")]
NodeOption = Annotated[int | None, typer.Option("--node", help="A node, by its id (node.id).")]
RouterOption = Annotated[str | None, typer.Option("--router", help="A router (`camnet router`, zenohd), by name.")]
OperatorOption = Annotated[str | None, typer.Option("--operator", help="An operator's laptop, by name: it may "
                                                    "only read and ask status.")]
ForceOption = Annotated[bool, typer.Option("--force", help="Replace existing files.")]


def _certs():
    try:
        from camnet import certs
    except ModuleNotFoundError as e:
        if e.name and e.name.startswith("cryptography"):
            raise MissingPackageError("cryptography", "camnet certs") from None
        raise
    return certs


@app.command("init")
def init_cmd(
    directory: DirOption,
    network: Annotated[str, typer.Option("--network", "-n", help="Network name (node.network in the configs).")],
    days: Annotated[int, typer.Option("--days", help="Validity of the CA certificate.")] = 3650,
    force: ForceOption = False,
) -> None:
    """Make the network CA: an ECDSA P-256 key (ca.key, 0600) and its self-signed certificate (ca.pem).

    Example: camnet certs init --dir pki/lab --network lab
    """
    certs = _certs()
    p = certs.Pki.init(directory, network, days=days, force=force)
    typer.echo(f"network {network!r}: CA {p.reg['ca']['cn']} in {directory} (valid until "
               f"{p.reg['ca']['not_after']}); keep ca.key off the nodes")


@app.command("issue")
def issue_cmd(
    directory: DirOption,
    node: NodeOption = None,
    router: RouterOption = None,
    operator: OperatorOption = None,
    host: Annotated[list[str], typer.Option("--host", help="A DNS name or IP address others connect to it by "
                                            "(repeat; localhost, 127.0.0.1 and ::1 are always in).")] = [],  # noqa: B006
    days: Annotated[int, typer.Option("--days", help="Validity of the certificate.")] = 730,
    force: ForceOption = False,
) -> None:
    """Make a key and a certificate signed by the network CA for one node, router or operator, and rewrite the
    ACL (acl.json5 and every config `certs config` wrote) so the network accepts it.

    Example: camnet certs issue --dir pki/lab --node 3 --host cam03.lab.example
    """
    certs = _certs()
    p = certs.Pki.open(directory)
    ident = certs.identity(node, router, operator)
    rec = p.issue(ident, hosts=tuple(host), days=days, force=force)
    key, cert = p.paths(ident)
    typer.echo(f"{ident.label}: CN {rec['cn']}, serial {rec['serial']}, until {rec['not_after']}; "
               f"{key} (0600), {cert}")


@app.command("revoke")
def revoke_cmd(
    directory: DirOption,
    node: NodeOption = None,
    router: RouterOption = None,
    operator: OperatorOption = None,
    reason: Annotated[str, typer.Option("--reason", help="key_compromise, cessation_of_operation, superseded or "
                                        "unspecified (recorded in crl.pem).")] = "key_compromise",
) -> None:
    """Revoke one identity's certificate: crl.pem lists it, and the ACL (acl.json5 and every config `certs config`
    wrote) drops its common name, so every router that runs the new config refuses it. Copy the configs to the
    routers and restart them: Zenoh reads its ACL at start only.

    Example: camnet certs revoke --dir pki/lab --node 3
    """
    certs = _certs()
    p = certs.Pki.open(directory)
    ident = certs.identity(node, router, operator)
    rec = p.revoke(ident, reason)
    cfgs = [c["output"] for label, c in p.reg["configs"].items() if label != ident.label]
    typer.echo(f"{ident.label}: CN {rec['cn']} (serial {rec['serial']}) revoked; rewritten: crl.pem, acl.json5"
               + "".join(f", {c}" for c in cfgs) + ". Restart every router and peer with its new config.")


@app.command("config")
def config_cmd(
    directory: DirOption,
    node: NodeOption = None,
    router: RouterOption = None,
    operator: OperatorOption = None,
    mode: Annotated[str | None, typer.Option("--mode", help="router (a node's and a router's default), peer or "
                                             "client (an operator's).")] = None,
    listen: Annotated[list[str] | None, typer.Option("--listen", help="tls/ endpoint(s) to listen on (default "
                                                     "tls/0.0.0.0:7448 unless a client).")] = None,
    connect: Annotated[list[str], typer.Option("--connect", help="tls/ endpoint(s) of its neighbours or its "
                                               "router (repeat).")] = [],  # noqa: B006
    install_dir: Annotated[str | None, typer.Option("--install-dir", help="Where the identity's key, certificate "
                                                    "and ca.pem lie on its machine (default: this directory).")]
    = None,
    output: Annotated[Path | None, typer.Option("--output", "-o", help="Config file to write (default "
                                                "DIR/zenoh/<identity>.json5).")] = None,
) -> None:
    """Write one identity's Zenoh config: mutual TLS with the network CA and its certificate, and (routers and
    peers) the network's ACL. `[zenoh] config_file` of a node, `camnet router --zenoh-config`, or the operator's
    `--zenoh-config` take it; every later issue and revoke rewrites it.

    Example: camnet certs config --dir pki/lab --node 3 --connect tls/cam02.lab.example:7448
    """
    certs = _certs()
    p = certs.Pki.open(directory)
    ident = certs.identity(node, router, operator)
    out = p.write_config(ident, mode=mode, listen=listen, connect=list(connect), install_dir=install_dir,
                         output=output)
    typer.echo(str(out))


@app.command("list")
def list_cmd(directory: DirOption) -> None:
    """Every certificate of the network: identity, common name, status, validity.

    Example: camnet certs list --dir pki/lab
    """
    from rich.console import Console
    from rich.table import Table

    certs = _certs()
    p = certs.Pki.open(directory)
    t = Table(title=f"network {p.network}: CA {p.reg['ca']['cn']} until {p.reg['ca']['not_after']}")
    for col in ("identity", "common name", "status", "serial", "not after", "hosts"):
        t.add_column(col)
    for c in p.reg["certificates"]:
        status = c["status"] if c["status"] == "valid" else f"revoked {c['revoked_at']} ({c['reason']})"
        t.add_row(f"{c['role']}-{c['name']}", c["cn"], status, c["serial"][:16], c["not_after"],
                  ", ".join(h for h in c["hosts"] if h not in certs.LOCAL_SANS) or "-")
    Console(width=160).print(t)

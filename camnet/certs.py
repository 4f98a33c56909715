"""A network's enrolment (docs/security.md): its certificate authority, the certificates it signs for nodes,
routers and operators, their revocation, and the Zenoh configs (mutual TLS + access control) that let only
enrolled nodes publish on the network's keys and the operators only read and ask status.

Everything lives in one directory (`--dir`), described by `network.json` (format `camnet.pki/1`):

    ca.key ca.pem           the network CA (ECDSA P-256); ca.key never leaves this directory
    <role>-<name>.key .pem  one identity's key (0600) and certificate: node-3, router-hub, operator-alice
    crl.pem                 the CA's revocation list (for tools that read CRLs; Zenoh 1.10 does not)
    acl.json5               the `access_control` block every router and peer of the network runs
    zenoh/<identity>.json5  a complete Zenoh config per identity (`camnet certs config`)

Zenoh matches ACL subjects by exact certificate common name (CN), so the ACL lists the CN of every valid
certificate; a revoked certificate's CN is left out and falls to the default, deny. Each certificate's CN is
unique: the first of an identity is `camnet-<net>-<role>-<name>`, a later one `...-<name>.<k>`, so a revoked
CN never becomes valid again by a re-issue.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import ipaddress
import json
import os
import re
import tempfile
import textwrap
from dataclasses import dataclass
from pathlib import Path

from cryptography import x509
from cryptography.hazmat.primitives import hashes, serialization
from cryptography.hazmat.primitives.asymmetric import ec
from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

from camnet.errors import ConfigError, InputError
from camnet.transport.zenoh_transport import KeySpace

FORMAT = "camnet.pki/1"
CA_DAYS = 3650
CERT_DAYS = 730
CRL_DAYS = 365
DEFAULT_LISTEN = "tls/0.0.0.0:7448"
LOCAL_SANS = ("localhost", "127.0.0.1", "::1")  # so every certificate also serves tests and a local router
# the messages a node or router may exchange on the network's keys, both ways (every kind Zenoh's ACL knows)
NETWORK_MESSAGES = ("put", "delete", "declare_subscriber", "query", "reply", "declare_queryable",
                    "liveliness_token", "declare_liveliness_subscriber", "liveliness_query")
_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_-]{0,31}")
_DNS = re.compile(r"(?=.{1,253}$)([A-Za-z0-9_]([A-Za-z0-9_-]{0,61}[A-Za-z0-9])?)(\.[A-Za-z0-9_]([A-Za-z0-9_-]{0,61}"
                  r"[A-Za-z0-9])?)*")


@dataclass(frozen=True)
class Identity:
    """Who a certificate is for: a node (its id), a router or an operator (a short name)."""

    role: str
    name: str

    @property
    def label(self) -> str:
        """The file stem and the registry's key: node-3, router-hub, operator-alice."""
        return f"{self.role}-{self.name}"

    def base_cn(self, network: str) -> str:
        return f"camnet-{network}-{self.role}-{self.name}"


def identity(node: int | None = None, router: str | None = None, operator: str | None = None) -> Identity:
    """The one identity given by --node, --router or --operator (checked)."""
    given = [(r, v) for r, v in (("node", node), ("router", router), ("operator", operator)) if v is not None]
    if len(given) != 1:
        raise InputError("give exactly one of --node ID, --router NAME or --operator NAME", where="--node")
    role, v = given[0]
    if role == "node":
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < 0xFFFF:
            raise InputError(f"a node id is an integer in 0..65534 (node.id), found {v!r}", where="--node")
        return Identity("node", str(v))
    if not isinstance(v, str) or not _NAME.fullmatch(v):
        raise InputError(f"a {role} name is 1-32 letters, digits, '-' or '_' starting with a letter or digit, "
                         f"found {v!r}", where=f"--{role}")
    return Identity(role, v)


# ------------------------------------------------------------------------------------------------
# Files
# ------------------------------------------------------------------------------------------------
def _write(path: Path, data: bytes, mode: int = 0o644) -> None:
    """Atomically (temp file in the same directory, fsync, rename), created with `mode` from the start."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(fd, mode)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def _key_pem(key) -> bytes:
    return key.private_bytes(serialization.Encoding.PEM, serialization.PrivateFormat.PKCS8,
                             serialization.NoEncryption())


def _now() -> dt.datetime:
    return dt.datetime.now(dt.UTC).replace(microsecond=0)


def _iso(t: dt.datetime) -> str:
    return t.astimezone(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _fingerprint(cert) -> str:
    return cert.fingerprint(hashes.SHA256()).hex()


class Pki:
    """One network's enrolment directory (network.json and the files it names)."""

    def __init__(self, directory: str | Path) -> None:
        self.dir = Path(directory)
        self.registry_path = self.dir / "network.json"
        self.reg: dict = {}

    # -- loading ------------------------------------------------------------------------------------
    @classmethod
    def open(cls, directory: str | Path) -> Pki:
        """An initialised directory (`camnet certs init`), else an InputError saying how to make one."""
        p = cls(directory)
        if not p.registry_path.is_file() or not (p.dir / "ca.key").is_file() or not (p.dir / "ca.pem").is_file():
            raise InputError(f"no network CA in {p.dir} (network.json, ca.key, ca.pem); make one with "
                             f"`camnet certs init --dir {p.dir} --network NAME`", where="--dir")
        try:
            p.reg = json.loads(p.registry_path.read_text())
        except ValueError as e:
            raise ConfigError(f"not valid JSON: {e}", where=str(p.registry_path)) from None
        if p.reg.get("format") != FORMAT:
            raise ConfigError(f"format must be {FORMAT!r}, found {p.reg.get('format')!r}", where=str(p.registry_path))
        return p

    @property
    def network(self) -> str:
        return self.reg["network"]

    def ca(self):
        key = serialization.load_pem_private_key((self.dir / "ca.key").read_bytes(), password=None)
        cert = x509.load_pem_x509_certificate((self.dir / "ca.pem").read_bytes())
        return key, cert

    def save(self) -> None:
        _write(self.registry_path, (json.dumps(self.reg, indent=2) + "\n").encode())

    def paths(self, ident: Identity) -> tuple[Path, Path]:
        return self.dir / f"{ident.label}.key", self.dir / f"{ident.label}.pem"

    def records(self, ident: Identity) -> list[dict]:
        return [c for c in self.reg["certificates"] if c["role"] == ident.role and c["name"] == ident.name]

    def current(self, ident: Identity) -> dict | None:
        """The identity's valid certificate, if any."""
        valid = [c for c in self.records(ident) if c["status"] == "valid"]
        return valid[-1] if valid else None

    def valid_cns(self, *roles: str) -> list[str]:
        return sorted(c["cn"] for c in self.reg["certificates"] if c["status"] == "valid" and c["role"] in roles)

    # -- commands -----------------------------------------------------------------------------------
    @classmethod
    def init(cls, directory: str | Path, network: str, *, days: int = CA_DAYS, force: bool = False) -> Pki:
        """A new network CA: an ECDSA P-256 key and a self-signed certificate, an empty registry and CRL."""
        KeySpace(network)  # the network name's rules (a ConfigError naming node.network)
        if days < 1:
            raise InputError(f"must be ≥ 1, found {days}", where="--days")
        p = cls(directory)
        existing = [f for f in ("network.json", "ca.key", "ca.pem") if (p.dir / f).exists()]
        if existing and not force:
            raise InputError(f"{', '.join(existing)} already exist in {p.dir}: a new CA makes every certificate "
                             "it signed useless (give --force to replace it)", where="--dir")
        if not p.dir.exists():
            p.dir.mkdir(parents=True)
            os.chmod(p.dir, 0o700)  # the CA key's directory: nobody else lists it
        key = ec.generate_private_key(ec.SECP256R1())
        name = x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "camnet"),
                          x509.NameAttribute(NameOID.COMMON_NAME, f"camnet-{network}-ca")])
        t0 = _now()
        cert = (x509.CertificateBuilder().subject_name(name).issuer_name(name).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(t0 - dt.timedelta(minutes=5)).not_valid_after(t0 + dt.timedelta(days=days))
                .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=False, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=False,
                                             key_cert_sign=True, crl_sign=True, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .sign(key, hashes.SHA256()))
        _write(p.dir / "ca.key", _key_pem(key), 0o600)
        _write(p.dir / "ca.pem", cert.public_bytes(serialization.Encoding.PEM))
        p.reg = {"format": FORMAT, "network": network,
                 "ca": {"cn": f"camnet-{network}-ca", "serial": format(cert.serial_number, "x"),
                        "not_after": _iso(cert.not_valid_after_utc), "sha256": _fingerprint(cert)},
                 "crl_number": 0, "certificates": [], "configs": {}}
        p.regenerate()
        return p

    def issue(self, ident: Identity, *, hosts: tuple[str, ...] = (), days: int = CERT_DAYS,
              force: bool = False) -> dict:
        """A key and a certificate for `ident` signed by the CA. The identity's valid certificate, if any, is
        superseded (revoked, reason superseded) — only with `force`, as are existing files."""
        if days < 1:
            raise InputError(f"must be ≥ 1, found {days}", where="--days")
        key_path, cert_path = self.paths(ident)
        old = self.current(ident)
        existing = [p.name for p in (key_path, cert_path) if p.exists()]
        if (old or existing) and not force:
            what = f"{ident.label} holds a valid certificate ({old['cn']})" if old else ", ".join(existing) + " exist"
            raise InputError(f"{what} in {self.dir}; give --force to issue a new one (the old one is revoked)",
                             where=f"--{ident.role}")
        if not hosts and self.records(ident):  # a re-issue keeps the names others reach it by
            hosts = tuple(h for h in self.records(ident)[-1]["hosts"] if h not in LOCAL_SANS)
        sans = _sans(hosts)
        ca_key, ca_cert = self.ca()
        n = len(self.records(ident))
        cn = ident.base_cn(self.network) + (f".{n + 1}" if n else "")
        if len(cn) > 64:  # X.509's upper bound for a common name
            raise InputError(f"the common name {cn!r} is longer than 64 characters: use a shorter network or "
                             f"{ident.role} name", where=f"--{ident.role}")
        key = ec.generate_private_key(ec.SECP256R1())
        t0 = _now()
        not_after = min(t0 + dt.timedelta(days=days), ca_cert.not_valid_after_utc)
        # operators only connect: a client-only certificate cannot serve as a router's TLS listener
        usages = [ExtendedKeyUsageOID.CLIENT_AUTH] if ident.role == "operator" else [
            ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
        cert = (x509.CertificateBuilder()
                .subject_name(x509.Name([x509.NameAttribute(NameOID.ORGANIZATION_NAME, "camnet"),
                                         x509.NameAttribute(NameOID.ORGANIZATIONAL_UNIT_NAME, ident.role),
                                         x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
                .issuer_name(ca_cert.subject).public_key(key.public_key())
                .serial_number(x509.random_serial_number())
                .not_valid_before(t0 - dt.timedelta(minutes=5)).not_valid_after(not_after)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                .add_extension(x509.KeyUsage(digital_signature=True, content_commitment=False,
                                             key_encipherment=False, data_encipherment=False, key_agreement=False,
                                             key_cert_sign=False, crl_sign=False, encipher_only=False,
                                             decipher_only=False), critical=True)
                .add_extension(x509.ExtendedKeyUsage(usages), critical=False)
                .add_extension(x509.SubjectAlternativeName(sans), critical=False)
                .add_extension(x509.SubjectKeyIdentifier.from_public_key(key.public_key()), critical=False)
                .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        if old:
            old.update(status="revoked", revoked_at=_iso(t0), reason="superseded")
        rec = {"role": ident.role, "name": ident.name, "cn": cn, "serial": format(cert.serial_number, "x"),
               "hosts": [str(s.value) for s in sans], "not_before": _iso(cert.not_valid_before_utc),
               "not_after": _iso(cert.not_valid_after_utc), "sha256": _fingerprint(cert), "status": "valid",
               "revoked_at": None, "reason": None}
        _write(key_path, _key_pem(key), 0o600)
        _write(cert_path, cert.public_bytes(serialization.Encoding.PEM))
        self.reg["certificates"].append(rec)
        self.regenerate()
        return rec

    def revoke(self, ident: Identity, reason: str = "key_compromise") -> dict:
        """Mark the identity's valid certificate revoked; the CRL, the ACL and every recorded config follow."""
        rec = self.current(ident)
        if rec is None:
            had = self.records(ident)
            state = f"its certificates are all revoked ({', '.join(c['cn'] for c in had)})" if had else \
                "it was never issued a certificate"
            raise InputError(f"{ident.label} has no valid certificate to revoke: {state}", where=f"--{ident.role}")
        if reason not in _REASONS:
            raise InputError(f"must be one of {', '.join(_REASONS)}, found {reason!r}", where="--reason")
        rec.update(status="revoked", revoked_at=_iso(_now()), reason=reason)
        self.regenerate()
        return rec

    # -- what the network runs ----------------------------------------------------------------------
    def access_control(self) -> dict:
        """Zenoh's `access_control` block: default deny; the valid node and router certificates may exchange
        every message on camnet/<net>/**; the valid operator certificates may subscribe there, ask status
        (`camnet/<net>/*/status`) and liveliness, and receive puts, replies and tokens — never put or answer."""
        root = KeySpace(self.network).root
        rules = [
            {"id": "network", "messages": list(NETWORK_MESSAGES), "flows": ["ingress", "egress"],
             "permission": "allow", "key_exprs": [f"{root}/**"]},
            {"id": "operator-read", "messages": ["declare_subscriber", "declare_liveliness_subscriber",
                                                 "liveliness_query"],
             "flows": ["ingress"], "permission": "allow", "key_exprs": [f"{root}/**"]},
            {"id": "operator-status", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
             "key_exprs": [KeySpace(self.network).status("*")]},
            {"id": "operator-receive", "messages": ["put", "reply", "liveliness_token"], "flows": ["egress"],
             "permission": "allow", "key_exprs": [f"{root}/**"]},
        ]
        subjects, policies = [], []
        nodes, operators = self.valid_cns("node", "router"), self.valid_cns("operator")
        # Zenoh refuses an empty list of common names (an empty subject would be a wildcard): leave it out
        if nodes:
            subjects.append({"id": "enrolled-nodes", "cert_common_names": nodes})
            policies.append({"id": "nodes", "rules": ["network"], "subjects": ["enrolled-nodes"]})
        if operators:
            subjects.append({"id": "enrolled-operators", "cert_common_names": operators})
            policies.append({"id": "operators", "rules": ["operator-read", "operator-status", "operator-receive"],
                             "subjects": ["enrolled-operators"]})
        used = {r for p in policies for r in p["rules"]}
        return {"enabled": True, "default_permission": "deny", "rules": [r for r in rules if r["id"] in used],
                "subjects": subjects, "policies": policies}

    def zenoh_config(self, ident: Identity, *, mode: str | None = None, listen: list[str] | None = None,
                     connect: list[str] | None = None, install_dir: str | None = None) -> dict:
        """A complete Zenoh config for `ident`: mTLS with the network CA and its own certificate, multicast
        scouting and gossip off, and (routers and peers, which accept links) the network's ACL."""
        if self.current(ident) is None:
            raise InputError(f"{ident.label} has no valid certificate; issue one first with "
                             f"`camnet certs issue --dir {self.dir} --{ident.role} {ident.name}`",
                             where=f"--{ident.role}")
        mode = mode or ("client" if ident.role == "operator" else "router")
        if mode not in ("router", "peer", "client"):
            raise InputError(f"must be router, peer or client, found {mode!r}", where="--mode")
        if ident.role == "operator" and mode != "client":
            raise InputError("an operator is a client (it only reads and asks status)", where="--mode")
        listen = list(listen) if listen is not None else ([] if mode == "client" else [DEFAULT_LISTEN])
        connect = list(connect or [])
        for where, eps in (("--listen", listen), ("--connect", connect)):
            for ep in eps:
                if not ep.startswith("tls/"):
                    raise InputError(f"an enrolled network links over tls/ only (mutual TLS), found {ep!r}",
                                     where=where)
        if mode == "client" and (listen or not connect):
            raise InputError("a client listens on nothing and connects to at least one router (--connect "
                             "tls/HOST:PORT)", where="--connect")
        files = Path(install_dir) if install_dir else self.dir.resolve()
        key, cert = (str(files / p.name) for p in self.paths(ident))
        tls = {"root_ca_certificate": str(files / "ca.pem"), "enable_mtls": True,
               "connect_private_key": key, "connect_certificate": cert,
               "verify_name_on_connect": True, "close_link_on_expiration": True}
        if mode != "client":
            tls.update(listen_private_key=key, listen_certificate=cert)
        # listen is written even when empty: Zenoh's default for a peer is a tcp/ listener
        cfg: dict = {"mode": mode, "listen": {"endpoints": listen}, "connect": {"endpoints": connect}}
        cfg["scouting"] = {"multicast": {"enabled": False}, "gossip": {"enabled": False}, "delay": 0}
        if mode != "client":
            cfg["timestamping"] = {"enabled": {"router": True, "peer": True, "client": True}}
        cfg["transport"] = {"link": {"tx": {"lease": 3000, "keep_alive": 4}, "tls": tls}}
        if mode != "client":
            cfg["access_control"] = self.access_control()
        return cfg

    def write_config(self, ident: Identity, *, mode: str | None = None, listen: list[str] | None = None,
                     connect: list[str] | None = None, install_dir: str | None = None,
                     output: str | Path | None = None) -> Path:
        """Write `ident`'s Zenoh config (default zenoh/<identity>.json5 here) and record its options, so every
        later issue or revoke rewrites it with the ACL of that moment."""
        self.zenoh_config(ident, mode=mode, listen=listen, connect=connect, install_dir=install_dir)  # checks
        out = Path(output).resolve() if output else (self.dir / "zenoh" / f"{ident.label}.json5").resolve()
        self.reg["configs"][ident.label] = {"role": ident.role, "name": ident.name, "mode": mode,
                                            "listen": None if listen is None else list(listen),
                                            "connect": list(connect or []), "install_dir": install_dir,
                                            "output": str(out)}
        self.regenerate()
        return out

    def regenerate(self) -> None:
        """The CRL, acl.json5, every recorded config, then network.json."""
        self.reg["crl_number"] = int(self.reg.get("crl_number", 0)) + 1
        _write(self.dir / "crl.pem", self._crl())
        _write(self.dir / "acl.json5", _json5({"access_control": self.access_control()},
                                              f"network {self.network}: the access_control block of every "
                                              "router and peer (`camnet certs`; `camnet certs config` puts it "
                                              "in each config)"))
        for label, c in self.reg["configs"].items():
            ident = Identity(c["role"], c["name"])
            if self.current(ident) is None:
                continue  # revoked: its config is left as it was, and the network refuses it anyway
            cfg = self.zenoh_config(ident, mode=c["mode"], listen=c["listen"], connect=c["connect"],
                                    install_dir=c["install_dir"])
            rec = self.current(ident)
            _write(Path(c["output"]), _json5(cfg, f"network {self.network}, {label} (CN {rec['cn']}): written by "
                                             "`camnet certs`, rewritten on every issue and revoke "
                                             "(docs/security.md)"))
        self.save()

    def _crl(self) -> bytes:
        ca_key, ca_cert = self.ca()
        t0 = _now()
        b = (x509.CertificateRevocationListBuilder().issuer_name(ca_cert.subject).last_update(t0)
             .next_update(min(t0 + dt.timedelta(days=CRL_DAYS), ca_cert.not_valid_after_utc))
             .add_extension(x509.CRLNumber(self.reg["crl_number"]), critical=False)
             .add_extension(x509.AuthorityKeyIdentifier.from_issuer_public_key(ca_key.public_key()),
                            critical=False))
        for c in self.reg["certificates"]:
            if c["status"] != "revoked":
                continue
            entry = (x509.RevokedCertificateBuilder().serial_number(int(c["serial"], 16))
                     .revocation_date(dt.datetime.strptime(c["revoked_at"], "%Y-%m-%dT%H:%M:%SZ")
                                      .replace(tzinfo=dt.UTC))
                     .add_extension(x509.CRLReason(_REASONS[c["reason"]]), critical=False).build())
            b = b.add_revoked_certificate(entry)
        return b.sign(ca_key, hashes.SHA256()).public_bytes(serialization.Encoding.PEM)


_REASONS = {"unspecified": x509.ReasonFlags.unspecified, "key_compromise": x509.ReasonFlags.key_compromise,
            "superseded": x509.ReasonFlags.superseded, "cessation_of_operation":
            x509.ReasonFlags.cessation_of_operation}


def _sans(hosts: tuple[str, ...]) -> list:
    out, seen = [], set()
    for h in (*LOCAL_SANS, *hosts):
        if h in seen:
            continue
        seen.add(h)
        try:
            out.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            if not _DNS.fullmatch(h):
                raise InputError(f"a host is a DNS name or an IP address, found {h!r}", where="--host") from None
            out.append(x509.DNSName(h))
    return out


def _json5(cfg: dict, comment: str) -> bytes:
    return ("".join(f"// {ln}\n" for ln in textwrap.wrap(comment, 110)) + _dump(cfg) + "\n").encode()


def _dump(v, indent: str = "") -> str:
    """JSON, objects one key a line, a list of scalars on one line (the shape of configs/zenoh/)."""
    if isinstance(v, dict):
        inner = indent + "  "
        return "{\n" + ",\n".join(f"{inner}{json.dumps(k)}: {_dump(x, inner)}" for k, x in v.items()) + f"\n{indent}}}"
    if isinstance(v, list) and any(isinstance(x, dict | list) for x in v):
        inner = indent + "  "
        return "[\n" + ",\n".join(inner + _dump(x, inner) for x in v) + f"\n{indent}]"
    return json.dumps(v)

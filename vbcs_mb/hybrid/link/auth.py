"""The lab link's key: the key file shared by client and lab, and the keys derived from it.

A key file holds one line of at least 64 hex digits (256 bits) and is readable by its owner
only (mode 0600); ``vbcs lab --make-key FILE`` writes one (256 bits from the OS's random source).
A key anyone could guess is refused (:func:`weakness`): one published in the docs, all one byte,
a repeated pattern, a counting sequence, few distinct bytes, or the hex of text. Every datagram of the link carries
an HMAC-SHA256 tag (``docs/protocol.md``) under one of three keys, all derived from the file's:

* ``K``, the file's key: HELLO (client -> lab);
* ``hello_key(K, Nc)`` = HMAC(K, "vbcs-mb hello" 0x00 Nc): the lab's answer to the HELLO that
  carried the client nonce ``Nc`` (HELLO_ACK, or ERROR), so an old answer cannot pass for a new one;
* ``session_key(K, Nc, Nl, S)`` = HMAC(K, "vbcs-mb session" 0x00 Nc Nl S): every later datagram of
  session ``S`` (u32 little-endian, chosen by the lab), ``Nl`` the lab's nonce in the HELLO_ACK.
  A datagram of one session never authenticates in another.

Without a key (a lab on loopback only) the same tags are computed under the empty key: they
check integrity, not who sent the datagram.

>>> k = Key.from_secret(bytes(range(32)))
>>> k
Key(id=0xe5ef67dc)
>>> len(session_key(k, bytes(16), bytes(16), 7).secret), session_key(k, bytes(16), bytes(16), 7).id == k.id
(32, True)
"""

from __future__ import annotations

import hashlib
import hmac
import os
import secrets
import stat
from dataclasses import dataclass
from pathlib import Path

from ...errors import KeyFileError

KEY_BYTES = 32  # a new key: 256 bits
MIN_KEY_BYTES = 32  # a key file must hold at least this many
NONCE_BYTES = 16


@dataclass(frozen=True, repr=False)
class Key:
    """An HMAC-SHA256 key and the id of the key file it comes from (``id`` 0: no key)."""

    secret: bytes
    id: int

    @classmethod
    def from_secret(cls, secret: bytes | None) -> "Key":
        if not secret:
            return NO_KEY
        kid = int.from_bytes(hashlib.sha256(b"vbcs-mb key id\0" + secret).digest()[:4], "little")
        return cls(bytes(secret), kid or 1)

    @property
    def keyed(self) -> bool:
        return self.id != 0

    def tag(self, data) -> bytes:
        return hmac.digest(self.secret, data, "sha256")

    def derive(self, label: bytes, data: bytes) -> "Key":
        return Key(hmac.digest(self.secret, label + b"\0" + data, "sha256"), self.id)

    def __repr__(self) -> str:  # never the secret
        return f"Key(id={self.id:#010x})"


NO_KEY = Key(b"", 0)


def as_key(key) -> Key:
    """A :class:`Key` from a Key, raw bytes or None (no key)."""
    return key if isinstance(key, Key) else Key.from_secret(key)


def hello_key(key: Key, client_nonce: bytes) -> Key:
    return key.derive(b"vbcs-mb hello", client_nonce)


def session_key(key: Key, client_nonce: bytes, lab_nonce: bytes, session: int) -> Key:
    return key.derive(b"vbcs-mb session", client_nonce + lab_nonce + int(session).to_bytes(4, "little"))


def nonce() -> bytes:
    return secrets.token_bytes(NONCE_BYTES)


#: keys printed in docs/protocol.md (its test vector and the keys derived there): known to everyone
KNOWN = {bytes(range(32)), bytes.fromhex("f82c12b8ffa74767b4c4b49e48a25d12d57f29640111b21dfdb9fca29de5dc12"),
         bytes.fromhex("efa2e6f3ec913df132f27b0945ccd6396cda7c1de1134c7875bbdb336e4db48f")}
MIN_DISTINCT = 16  # distinct byte values (and successive differences) in a key: a random 32-byte one has ~30


def weakness(secret: bytes) -> str:
    """Why ``secret`` is a key anyone could guess, or "". Random 32 bytes pass every test but with a
    probability below 1e-13 (they hold ~30 distinct values and ~30 distinct steps between neighbours;
    all 32 printable: (95/256)^32 = 2e-14).

    >>> weakness(bytes(32)), weakness(bytes(range(32))), weakness(b"abcd" * 8)
    ('all its bytes are 0x00', 'it is the test-vector key printed in docs/protocol.md', 'it repeats a 4-byte pattern')
    >>> weakness(secrets.token_bytes(32))
    ''
    """
    b = bytes(secret)
    if b in KNOWN or b[:32] in KNOWN:
        return "it is the test-vector key printed in docs/protocol.md"
    if len(set(b)) == 1:
        return f"all its bytes are 0x{b[0]:02x}"
    period = next((p for p in range(1, len(b) // 2 + 1) if b == (b[:p] * (len(b) // p + 1))[:len(b)]), 0)
    if period:
        return f"it repeats a {period}-byte pattern"
    steps = {(y - x) % 256 for x, y in zip(b, b[1:])}
    if len(steps) < MIN_DISTINCT:
        return f"it is a regular sequence (only {len(steps)} distinct steps between its bytes)"
    if len(set(b)) < MIN_DISTINCT:
        return f"it has only {len(set(b))} distinct byte values"
    if all(0x20 <= x < 0x7F for x in b):
        return "it is the hex of text (a passphrase), not random bytes"
    return ""


def read_key_file(path, where: str = "--key") -> Key:
    """The key in ``path``; KeyFileError naming ``where`` (the option or scenario key) if unusable."""
    p = Path(path)
    head = f"{where} {p}"
    try:
        st = p.stat()
    except FileNotFoundError:
        raise KeyFileError(f"{head}: file not found (make one with vbcs lab --make-key {p})") from None
    except OSError as e:
        raise KeyFileError(f"{head}: cannot read: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{head}: not a regular file")
    if os.name == "posix" and st.st_mode & 0o077:
        raise KeyFileError(f"{head}: readable by others (mode {stat.S_IMODE(st.st_mode):04o}): expected a file only "
                           f"its owner can read (chmod 600 {p})")
    if st.st_size > 4096:
        raise KeyFileError(f"{head}: {st.st_size} bytes: expected one line of hex digits")
    try:
        text = p.read_text(encoding="ascii").strip()
        secret = bytes.fromhex(text)
    except (UnicodeDecodeError, ValueError):
        raise KeyFileError(f"{head}: expected one line of hex digits (at least {2 * MIN_KEY_BYTES}), "
                           f"e.g. from vbcs lab --make-key FILE") from None
    except OSError as e:
        raise KeyFileError(f"{head}: cannot read: {e.strerror or e}") from None
    if len(secret) < MIN_KEY_BYTES:
        raise KeyFileError(f"{head}: a {8 * len(secret)}-bit key is too short: expected at least "
                           f"{2 * MIN_KEY_BYTES} hex digits ({8 * MIN_KEY_BYTES} bits)")
    why = weakness(secret)
    if why:
        raise KeyFileError(f"{head}: a key anyone could guess ({why}): expected random bytes; make one with "
                           f"vbcs lab --make-key FILE")
    return Key.from_secret(secret)


def make_key_file(path) -> Key:
    """Write a new random key to ``path`` (mode 0600); refuse to overwrite an existing file."""
    p = Path(path)
    secret = secrets.token_bytes(KEY_BYTES)
    while weakness(secret):  # (never seen: below 1e-13)
        secret = secrets.token_bytes(KEY_BYTES)
    try:
        fd = os.open(p, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        raise KeyFileError(f"--make-key {p}: the file exists; a key is never overwritten (remove it first)") from None
    except OSError as e:
        raise KeyFileError(f"--make-key {p}: cannot create: {e.strerror or e}") from None
    with os.fdopen(fd, "w", encoding="ascii") as f:
        f.write(secret.hex() + "\n")
    return Key.from_secret(secret)


def link_key(key_file=None, scenario=None):
    """The link's key: ``key_file`` (the ``--key`` option) if given, else the scenario's ``hybrid.key_file``
    (relative to the scenario), else no key."""
    if key_file:
        return read_key_file(key_file, "--key")
    name = scenario["hybrid.key_file"] if scenario is not None else ""
    if not name:
        return NO_KEY
    p = Path(name)
    return read_key_file(p if p.is_absolute() else Path(scenario.path).parent / p, f"{scenario.path}: hybrid.key_file:")

"""Reading an archive: unpacked with every member checked (names, links, sizes, checksums,
the manifest), then its rows validated (``db.bundles.rows``): ``read_bundle`` -> ``Bundle``."""

from __future__ import annotations

import hashlib
import json
import re
import tarfile
import zlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from db.bundles.format import (
    BUNDLE_FORMAT,
    COPY_CHUNK_BYTES,
    DEFAULT_MAX_BYTES,
    FORMAT_VERSION,
    MANIFEST,
    TABLE_MEMBERS,
    BundleError,
    BundleTooLarge,
    schema_revisions,
)
from db.bundles.rows import BundleRows, check_tables


def check_member_name(name: str) -> str:
    """``name`` without a trailing slash, if it is a safe relative path; else ``BundleError``."""
    if not name or "\x00" in name:
        raise BundleError("empty or NUL-containing member name", member=repr(name))
    if "\\" in name:
        raise BundleError("member name contains a backslash", member=name)
    if name.startswith("/") or re.match(r"^[A-Za-z]:", name):
        raise BundleError("absolute member path", member=name)
    parts = name.rstrip("/").split("/")
    if any(part in ("", ".", "..") for part in parts):
        raise BundleError(
            "member path is not a plain relative path (empty, '.' or '..' part)", member=name
        )
    return "/".join(parts)


@dataclass
class Bundle:
    """A validated bundle, unpacked into ``staging``."""

    staging: Path
    manifest: dict[str, Any]
    members: dict[str, Path]  # member -> unpacked file
    rows: BundleRows


def _reject_constant(value: str) -> Any:
    raise ValueError(f"{value} is not a finite number")


def _unpack(source: Path, staging: Path, max_bytes: int) -> dict[str, tuple[Path, str, int]]:
    """Every member, unpacked into ``staging``: name -> (file, sha256, size)."""
    size = source.stat().st_size
    if size > max_bytes:
        raise BundleTooLarge(f"the archive is {size} bytes, larger than the limit of {max_bytes}")
    unpacked: dict[str, tuple[Path, str, int]] = {}
    total = 0
    try:
        with tarfile.open(source, mode="r:gz") as tar:
            for member in tar:
                name = check_member_name(member.name)
                if member.isdir():
                    continue
                if member.issym() or member.islnk():
                    kind = "symbolic" if member.issym() else "hard"
                    raise BundleError(
                        f"is a {kind} link (to {member.linkname!r}); a bundle holds regular "
                        "files only",
                        member=name,
                    )
                if not member.isreg():
                    raise BundleError("is not a regular file", member=name)
                if name in unpacked:
                    raise BundleError("appears twice in the archive", member=name)
                total += member.size
                if total > max_bytes:
                    raise BundleTooLarge(
                        f"the archive unpacks to more than the limit of {max_bytes} bytes",
                        member=name,
                    )
                target = staging / name
                if staging.resolve() not in target.resolve().parents:
                    raise BundleError("member path leaves the archive", member=name)
                target.parent.mkdir(parents=True, exist_ok=True)
                handle = tar.extractfile(member)
                assert handle is not None
                digest, written = hashlib.sha256(), 0
                with handle, target.open("xb") as out:
                    for chunk in iter(lambda: handle.read(COPY_CHUNK_BYTES), b""):  # noqa: B023
                        written += len(chunk)
                        if written > member.size:
                            raise BundleError("holds more bytes than its header says", member=name)
                        digest.update(chunk)
                        out.write(chunk)
                unpacked[name] = (target, digest.hexdigest(), written)
    except (tarfile.TarError, EOFError, zlib.error, OSError) as error:
        raise BundleError(f"not a readable gzip-compressed tar archive ({error})") from None
    return unpacked


def _load_json(path: Path, member: str) -> Any:
    try:
        return json.loads(path.read_text(encoding="utf-8"), parse_constant=_reject_constant)
    except (UnicodeDecodeError, ValueError) as error:
        raise BundleError(f"not valid JSON ({error})", member=member) from None


def _check_manifest(manifest: Any, revisions: list[str]) -> dict[str, Any]:
    if not isinstance(manifest, dict):
        raise BundleError("expected a JSON object", member=MANIFEST)
    if manifest.get("format") != BUNDLE_FORMAT:
        raise BundleError(
            f"not an {BUNDLE_FORMAT} manifest (format {manifest.get('format')!r})",
            member=MANIFEST,
            field=["format"],
        )
    version = manifest.get("format_version")
    if not isinstance(version, int) or isinstance(version, bool) or version > FORMAT_VERSION:
        raise BundleError(
            f"bundle format version {version!r}: this code reads version {FORMAT_VERSION} "
            "(upgrade empc)",
            member=MANIFEST,
            field=["format_version"],
        )
    schema = manifest.get("schema_version")
    if schema not in revisions:
        raise BundleError(
            f"schema version {schema!r} is not one this code knows (its head is "
            f"{revisions[-1]}): the bundle was made by newer code; upgrade empc to import it",
            member=MANIFEST,
            field=["schema_version"],
        )
    if not isinstance(manifest.get("with_files"), bool):
        raise BundleError("expected true or false", member=MANIFEST, field=["with_files"])
    members = manifest.get("members")
    if not isinstance(members, dict):
        raise BundleError("expected an object", member=MANIFEST, field=["members"])
    for name, entry in members.items():
        if (
            not isinstance(entry, dict)
            or not isinstance(entry.get("sha256"), str)
            or not isinstance(entry.get("size"), int)
        ):
            raise BundleError(
                "expected {sha256, size}", member=MANIFEST, field=["members", str(name)]
            )
    return manifest


def _check_members(
    manifest: dict[str, Any], unpacked: Mapping[str, tuple[Path, str, int]]
) -> dict[str, Path]:
    listed: dict[str, dict[str, Any]] = manifest["members"]
    for name in unpacked:
        if name != MANIFEST and name not in listed:
            raise BundleError("is not listed in the manifest", member=name)
    for name, entry in listed.items():
        if name not in unpacked:
            raise BundleError(
                "listed in the manifest but missing from the archive", member=str(name)
            )
        _, digest, size = unpacked[name]
        if digest != entry["sha256"].lower() or size != entry["size"]:
            raise BundleError(
                f"sha256 checksum mismatch: the manifest says {entry['sha256']} "
                f"({entry['size']} bytes), the member is {digest} ({size} bytes)",
                member=name,
            )
    for table, member in TABLE_MEMBERS.items():
        if member not in listed:
            raise BundleError(f"the archive has no {table} table", member=member)
    return {name: path for name, (path, _, _) in unpacked.items() if name != MANIFEST}


def read_bundle(source: Path, staging: Path, *, max_bytes: int = DEFAULT_MAX_BYTES) -> Bundle:
    """Unpack ``source`` into ``staging`` and validate everything; ``BundleError`` if anything
    is wrong (``BundleTooLarge`` over ``max_bytes``, compressed or unpacked)."""
    unpacked = _unpack(source, staging, max_bytes)
    if MANIFEST not in unpacked:
        raise BundleError("the archive has no manifest", member=MANIFEST)
    revisions = schema_revisions()
    manifest = _check_manifest(_load_json(unpacked[MANIFEST][0], MANIFEST), revisions)
    members = _check_members(manifest, unpacked)
    tables: dict[str, list[dict[str, Any]]] = {}
    for table, member in TABLE_MEMBERS.items():
        rows = _load_json(members[member], member)
        if not isinstance(rows, list) or not all(isinstance(row, dict) for row in rows):
            raise BundleError("expected a list of objects", member=member)
        tables[table] = rows
    rows = check_tables(tables, members)
    return Bundle(staging=staging, manifest=manifest, members=members, rows=rows)

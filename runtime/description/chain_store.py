"""Spatial robots resolved once and remembered by the bytes of their inputs (CasADi-free).

Reading a URDF costs ~1.3 s of imports (yourdfpy, trimesh) plus, for a user's robot, ~1 s of
split measurement. Neither should be paid on every `codegen` no-op or every scenario load, so a
resolved chain is stored as JSON under `<cache root>/robots/<key>.json`, keyed by

- the URDF file's bytes (sha256), or the built-in name's file bytes,
- every other choice in the `[robot]` table (base/tool link, offset, locks, split, gravity, name),
- the symbolic sources (a change of the URDF reader or the split measurement re-reads).

A hit rebuilds the chain with `SpatialChain.from_dict` without touching yourdfpy; a miss (or a
store that cannot be written) reads the URDF as `spatial_robot.chain_from_mapping` does.

A store entry is not trusted: it carries the sha256 of its chain, and the chain is checked like
any input (`urdf_chain.check_chain`: sizes, finite rigid origins, unit axes, limits, masses and
inertias, the task split in range). An entry that fails either check is damaged and is replaced
by a fresh reading of the URDF, so a damaged store never changes results nor reaches CasADi.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from nullimpact.build.cache import default_root
from nullimpact.build.key import source_digest
from nullimpact.description.builtin import BUILTIN_ROBOTS, builtin_urdf, chain_from_mapping
from nullimpact.description.urdf_chain import SpatialChain, check_chain, read_urdf_bytes
from nullimpact.errors import ConfigError
from nullimpact.paths import os_path, read_regular_bytes

STORE_DIR = "robots"
STORE_FORMAT = 2
"""Version of an entry's layout ({"format", "sha256", "chain"}); entries of another are re-read."""
MAX_ENTRY_BYTES = 64 * 2**20
"""An entry is a chain of at most a few hundred bodies as JSON; a larger file is damage, not an entry."""


MAX_URDF_ELEMENTS = 1000
"""Most <link> (and most <joint>) elements a URDF may have. Real descriptions have tens to a few hundred
(the largest in example-robot-data, humanoids with hands, stay below 300); MuJoCo refuses a body tree
deeper than 1,024 ("depth limit exceeded"), which a chain of more links can reach, and parsing and
merging cost grow with the count. Checked on a streaming count, before the file is parsed as a tree."""


def check_urdf_size(urdf_bytes: bytes, source: str) -> None:
    """Refuse (one ConfigError) a URDF with more than MAX_URDF_ELEMENTS links or joints, counting the
    <robot>'s direct children as the parser streams them; XML errors are left to the reader to name."""
    from lxml import etree

    counts = {"link": 0, "joint": 0}
    depth = 0
    events = etree.iterparse(io.BytesIO(urdf_bytes), events=("start", "end"), resolve_entities=False, load_dtd=False,
                             no_network=True, remove_comments=True, remove_pis=True)
    try:
        for event, element in events:
            if event == "end":
                depth -= 1
                if depth == 1:  # a child of <robot> is done: drop it, so memory stays flat
                    element.clear()
                    while element.getprevious() is not None:
                        del element.getparent()[0]
                continue
            depth += 1
            if depth == 2 and element.tag in counts:
                counts[element.tag] += 1
                if counts[element.tag] > MAX_URDF_ELEMENTS:
                    raise ConfigError(
                        f"{source}: the URDF has more than {MAX_URDF_ELEMENTS:,} <{element.tag}> elements: a robot may "
                        f"have at most {MAX_URDF_ELEMENTS:,} (real arms have tens; MuJoCo refuses body trees deeper "
                        "than 1,024); is this a generated file?")
    except etree.XMLSyntaxError:
        return  # the reader refuses it with its own message


def _urdf_file(urdf: Any, base_dir: Path | None) -> Path | None:
    """The file a `urdf` entry names (None when it is not a usable string: the reader refuses it)."""
    if not isinstance(urdf, str) or not urdf or "\0" in urdf:
        return None
    if urdf in BUILTIN_ROBOTS:
        return builtin_urdf(urdf)
    path = Path(os_path(urdf))
    return base_dir / path if base_dir is not None and not path.is_absolute() else path


def request_key(data: Mapping[str, Any], base_dir: Path | None = None) -> str | None:
    """The store key of a `[robot]` table, or None when the file cannot be read (no caching)."""
    file = _urdf_file(data.get("urdf"), base_dir)
    if file is None:
        return None
    try:
        urdf_bytes = read_urdf_bytes(file, str(file))  # a FIFO, device or huge file is refused unread
    except ConfigError:
        return None  # the reader names the problem
    try:
        options = json.dumps({k: x for k, x in data.items() if k != "urdf"}, sort_keys=True)
    except (TypeError, ValueError):
        return None  # not JSON-able: let the validator name the bad value
    record = {
        "urdf": data["urdf"] if data["urdf"] in BUILTIN_ROBOTS else file.name,
        "urdf_sha256": hashlib.sha256(urdf_bytes).hexdigest(),
        "options": options,
        "sources": source_digest(),
    }
    return hashlib.sha256(json.dumps(record, sort_keys=True).encode()).hexdigest()


def _chain_digest(data: Any) -> str:
    return hashlib.sha256(json.dumps(data, sort_keys=True, allow_nan=False).encode()).hexdigest()


def _read(path: Path, file: Path | None) -> SpatialChain | None:
    """The stored chain, or None when the entry is missing, damaged or fails `check_chain`."""
    try:
        entry = json.loads(read_regular_bytes(path, "chain store entry", MAX_ENTRY_BYTES))
        if not isinstance(entry, dict) or entry.get("format") != STORE_FORMAT:
            return None
        data = entry["chain"]
        if entry.get("sha256") != _chain_digest(data):
            return None
        chain = SpatialChain.from_dict(data)
        if chain.task_joints is None:
            return None  # a resolved chain always has its split
        check_chain(chain, str(path))
    except Exception:  # any damage (bad JSON, wrong shapes or types, failed checks): read the URDF again
        return None
    return dataclasses.replace(chain, urdf=str(file) if file else "")


def _write(path: Path, chain: SpatialChain) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = chain.to_dict()
        text = json.dumps({"format": STORE_FORMAT, "sha256": _chain_digest(data), "chain": data})
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
        with os.fdopen(fd, "w") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except (OSError, ValueError):
        pass  # a read-only cache only costs the next caller the parse


def load_chain(
    data: Mapping[str, Any],
    source: str = "robot",
    path: str = "robot",
    base_dir: Path | None = None,
    root: Path | None = None,
) -> SpatialChain:
    """`chain_from_mapping` through the store: parse the URDF only when its inputs are new."""
    if not isinstance(data, Mapping):
        raise ConfigError(f"{source}: {path} = {data!r}: expected a [robot] table")
    file = _urdf_file(data.get("urdf"), base_dir)
    if file is not None:
        try:
            urdf_bytes = read_urdf_bytes(file, str(file))
        except ConfigError:
            pass  # the reader names the problem
        else:
            check_urdf_size(urdf_bytes, f"{source}: {path}.urdf = {data['urdf']!r}" if path else str(file))
    key = request_key(data, base_dir)
    store = (Path(root) if root is not None else default_root()) / STORE_DIR / f"{key}.json" if key else None
    if store is not None and store.is_file():
        chain = _read(store, file)
        if chain is not None:
            return chain
    urdf = data.get("urdf")
    if isinstance(urdf, str) and urdf not in BUILTIN_ROBOTS and "\0" not in urdf and os_path(urdf) != urdf:
        data = {**data, "urdf": os_path(urdf)}  # the reader opens it as given: in the form this locale can encode
    chain = chain_from_mapping(data, source, path, base_dir)
    if store is not None:
        _write(store, chain)
    return chain


def resolve_spatial(robot: SpatialChain | str | Path | Mapping[str, Any], base_dir: Path | None = None) -> SpatialChain:
    """A chain, a built-in name, a URDF path or a `[robot]` table, through the store."""
    if isinstance(robot, SpatialChain):
        return robot
    if isinstance(robot, Mapping):
        return load_chain(robot, base_dir=base_dir)
    if isinstance(robot, str) and robot in BUILTIN_ROBOTS:
        return load_chain({"urdf": robot}, base_dir=base_dir)
    if isinstance(robot, (str, Path)):
        return load_chain({"urdf": str(robot)}, source="", path="", base_dir=base_dir)
    raise ConfigError(f"robot = {robot!r}: expected a built-in name ({', '.join(BUILTIN_ROBOTS)}), a URDF path or a table")

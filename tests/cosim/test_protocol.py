"""The protocol's golden messages (tests/data/protocol/) in both directions, and docs/protocol.md
checked against the code: every struct and field it tables, every key expression it names."""
from __future__ import annotations

import json
import re
from dataclasses import fields
from pathlib import Path

import msgspec
import pytest

from cosim import bus
from cosim import messages as wire
from tests.protocol_examples import DECODERS, EXAMPLES, GOLDEN, SEAL_KEY, b64_to_bytes, named

DOC = Path(__file__).parent.parent.parent / "docs" / "protocol.md"


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_golden_bytes_decode_to_the_golden_json(name):
    body = (GOLDEN / f"{name}.msgpack").read_bytes()
    doc = json.loads((GOLDEN / f"{name}.json").read_text())
    msg = msgspec.msgpack.decode(body, type=DECODERS[name])
    assert type(msg).__name__ == doc["type"]
    assert msgspec.to_builtins(msg) == b64_to_bytes(doc["wire"])
    assert named(msg) == doc["named"]


@pytest.mark.parametrize("name", sorted(EXAMPLES))
def test_golden_json_encodes_to_the_golden_bytes(name):
    doc = json.loads((GOLDEN / f"{name}.json").read_text())
    msg = msgspec.convert(b64_to_bytes(doc["wire"]), type=DECODERS[name])
    assert wire.encode(msg) == (GOLDEN / f"{name}.msgpack").read_bytes()
    assert msg == EXAMPLES[name]  # the examples of tests/protocol_examples.py are these files


def test_the_golden_seal():
    doc = json.loads((GOLDEN / "sealed_tick.json").read_text())
    sealed = (GOLDEN / "sealed_tick.bin").read_bytes()
    body = (GOLDEN / doc["body"]).read_bytes()
    assert bytes.fromhex(doc["key_hex"]) == SEAL_KEY and sealed[16:] == body and sealed[:16].hex() == doc["tag_hex"]
    assert bus.seal(SEAL_KEY, doc["key_expr"], body) == sealed
    assert bus.unseal(SEAL_KEY, doc["key_expr"], sealed) == body


def _tables() -> dict[str, list[str]]:
    """Struct name -> the field names of its table in docs/protocol.md (### Name, then | # | field |)."""
    out, current = {}, None
    for line in DOC.read_text().splitlines():
        head = re.match(r"### (\w+)", line)
        if head:
            current = head.group(1)
            continue
        row = re.match(r"\| (\d+) \| `(\w+)` \|", line)
        if row and current is not None:
            out.setdefault(current, []).append(row.group(2))
    return out


def test_every_struct_of_the_doc_is_the_code_field_for_field():
    tables = _tables()
    structs = {name: cls for name, cls in vars(wire).items()
               if isinstance(cls, type) and issubclass(cls, msgspec.Struct) and not name.startswith("_")}
    assert set(tables) == set(structs), (sorted(tables), sorted(structs))
    for name, doc_fields in tables.items():
        assert list(structs[name].__struct_fields__) == doc_fields, name


def test_every_key_expression_of_the_doc_is_the_code():
    text = DOC.read_text()
    named_keys = set(re.findall(r"`(cosim/<run>/[a-z]+/<?[a-z]+>?)`", text))
    code = {bus.join_key("<run>", "<agent>"), bus.tick_key("<run>", "<agent>"), bus.reply_key("<run>", "<agent>"),
            bus.stop_key("<run>", "<agent>"), bus.alive_key("<run>", "<agent>"),
            bus.alive_key("<run>", bus.ORCHESTRATOR)}
    assert named_keys == code


def test_the_secret_fields_of_the_doc_are_the_code():
    text = DOC.read_text().split("## The secret", 1)[1].split("##", 1)[0]
    doc_fields = re.findall(r"^\| `(\w+)` \|", text, re.M)
    assert doc_fields == [f.name for f in fields(bus.Secret)]
    assert f"`{bus.SECRET_ENV}`" in text

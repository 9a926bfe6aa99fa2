import dataclasses
import json
import struct

import pytest
from conftest import shipped

from tradyn_agent.model.modelfile import FORMAT_VERSION, read_header
from tradyn_agent.model.network import TradynModel


def _safetensors(path, metadata) -> None:
    """A safetensors file with no tensors and this ``__metadata__``."""
    header = json.dumps({"__metadata__": metadata}).encode()
    path.write_bytes(struct.pack("<Q", len(header)) + header)


def test_the_header_is_what_load_reads(tmp_path):
    path = shipped("tradyn").save(tmp_path / "m.safetensors", metadata={"recipe": "tradyn", "seed": "4"})
    header = read_header(path)
    assert json.loads(header["config"]) == dataclasses.asdict(TradynModel.load(path).config)
    assert header["recipe"] == "tradyn" and header["seed"] == "4" and header["format_version"] == str(FORMAT_VERSION)


def test_files_that_are_no_model_files(tmp_path):
    with pytest.raises(FileNotFoundError, match="model file not found"):
        read_header(tmp_path / "missing.safetensors")
    with pytest.raises(IsADirectoryError, match="is a folder"):
        read_header(tmp_path)
    short = tmp_path / "short.safetensors"
    short.write_bytes(b"\x10\x00")
    with pytest.raises(ValueError, match="not a readable safetensors model file: no valid header length"):
        read_header(short)
    garbage = tmp_path / "garbage.safetensors"
    garbage.write_bytes(struct.pack("<Q", 5) + b"\xff\xfe{{{")
    with pytest.raises(ValueError, match="its header is not JSON"):
        read_header(garbage)
    other = tmp_path / "other.safetensors"
    _safetensors(other, {"format": "pt"})
    with pytest.raises(ValueError, match=r"is not a tradyn model \(format 'pt'\)"):
        read_header(other)
    newer = tmp_path / "newer.safetensors"
    _safetensors(newer, {"format": "tradyn-model", "format_version": "99", "config": "{}"})
    with pytest.raises(ValueError, match="model format version '99'; this tradyn reads 1"):
        read_header(newer)

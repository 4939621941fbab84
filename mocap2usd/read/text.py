"""Decoding source text: the readers' one way of turning file bytes into str."""

from __future__ import annotations

__all__ = ["decode_text"]


def decode_text(data: bytes) -> str:
    """Decode file bytes: UTF-8 (BOM stripped) if valid, else Latin-1, which never fails."""
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return data.decode("latin-1")

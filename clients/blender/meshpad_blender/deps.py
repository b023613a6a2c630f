"""The add-on's Python dependencies: ``meshpad_client`` and grpcio, protobuf and the rest,
unpacked into ``_vendor`` by ``build_zip.py`` (for each Python version and the platform the
zip was built for)."""

from __future__ import annotations

import os
import sys
from typing import Any

VENDOR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "_vendor")


class MissingDependency(Exception):
    """The vendored packages do not import in this Blender (wrong platform or Python)."""


def client() -> Any:
    """The ``meshpad_client`` module, with ``_vendor`` on ``sys.path``.

    Without numpy it imports too, as its wire layer (protos, errors, views, ``wire``), which
    is all the add-on uses (see ``remote``)."""
    if os.path.isdir(VENDOR) and VENDOR not in sys.path:
        # First, so the versions the generated code was made for win over any other copy.
        sys.path.insert(0, VENDOR)
    try:
        import meshpad_client
    except ImportError as e:
        py = f"{sys.version_info.major}.{sys.version_info.minor}"
        raise MissingDependency(
            f"the MeshPad client does not import ({e}): this add-on zip was not built for "
            f"Python {py} on {sys.platform}; build one with clients/blender/build_zip.py "
            f"--python {py}"
        ) from None
    return meshpad_client

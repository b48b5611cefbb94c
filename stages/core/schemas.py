"""Every artifact schema dex reads and writes, in one place.

Bump a schema's ``version`` whenever its layout changes; readers refuse other versions with a
message that names the producing command.
"""

from __future__ import annotations

from stages.core.artifacts import ArraySpec, Schema, register_schema

OBJECTS = register_schema(
    Schema(
        name="dex.objects",
        version=1,
        producer="dex objects --task TASK --out OUT.zarr",
        arrays={"index": ArraySpec(("instance",), "int32")},
        description="catalogue of object instances of one task and split",
    )
)

"""Configuration of a generated synthetic scene."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: Default focal length as a fraction of the image width (about 64 degrees horizontal FOV).
FOCAL_PER_WIDTH = 0.8


class SyntheticSceneConfig(BaseModel):
    """What to generate. The same configuration always produces byte-identical files.

    ``focal_px`` defaults to ``0.8 * width`` when not given. Night queries reuse the poses of
    the day queries with the same index (extra poses are drawn if there are more night queries).
    """

    model_config = ConfigDict(extra="forbid")

    seed: int = Field(
        default=0, ge=0, description="Seed of every random choice (scene, paths, noise)."
    )
    width: int = Field(default=640, ge=16, le=4096, description="Image width in pixels.")
    height: int = Field(default=480, ge=16, le=4096, description="Image height in pixels.")
    focal_px: float = Field(
        default=FOCAL_PER_WIDTH * 640, gt=0.0, description="Focal length in pixels (fx = fy)."
    )
    num_mapping: int = Field(
        default=24, ge=2, le=1000, description="Mapping images (split over two walks)."
    )
    num_query_day: int = Field(default=8, ge=0, le=1000, description="Day query images.")
    num_query_night: int = Field(default=8, ge=0, le=1000, description="Night query images.")
    supersample: int = Field(
        default=2, ge=1, le=4, description="Rays per pixel along each axis (anti-aliasing)."
    )

    @model_validator(mode="before")
    @classmethod
    def _focal_from_width(cls, data: Any) -> Any:
        # A focal length fixed in pixels would change the field of view with the image size.
        if isinstance(data, dict) and data.get("focal_px") is None:
            width = data.get("width", 640)
            if isinstance(width, (int, float)) and not isinstance(width, bool):
                return {**data, "focal_px": FOCAL_PER_WIDTH * width}
        return data


# The small street of the test suite and the quick benchmarks: 320x240, 8 mapping images, 3
# day and 3 night queries (a map in seconds on two cores).
SMALL_STREET = SyntheticSceneConfig(seed=3, width=320, height=240, num_mapping=8,
                                    num_query_day=3, num_query_night=3)

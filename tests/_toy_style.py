"""A style written as a new contributor would: one module, then one registry entry (tests/test_registry.py)."""

from __future__ import annotations

from torch_arelief.compose import composite
from torch_arelief.styles.base import DEFAULT_LIGHT, StyleBase, n_dot_l


class PosterShading(StyleBase):
    """Two tones: the relief value where the surface faces the light, its half elsewhere."""

    style_name = "poster"

    def __init__(
        self, arm="relief", light=DEFAULT_LIGHT, background=1.0, *, sigma=2.0, scale=0.05, convexity="auto"
    ) -> None:
        super().__init__(arm=arm, light=light, background=background, sigma=sigma, scale=scale, convexity=convexity)

    def shade_relief(self, fields, relief, light):
        normal = fields["normal"]
        lit = (n_dot_l(normal, self.light_for(light, normal)) > 0).to(normal.dtype)
        return composite(relief.clamp(0, 1) * (0.5 + 0.5 * lit), fields["mask"], self.background)

"""Off-screen ``rgb_array`` rendering with pygame (the optional ``render`` extra)."""

from __future__ import annotations

import os

import numpy as np

from ..errors import IdcontrolError


class RenderingUnavailable(IdcontrolError, ImportError):
    """pygame is not installed."""


class Renderer:
    """A small off-screen canvas: lines and rectangles, read back as an RGB array."""

    def __init__(self, width: int, height: int):
        os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        try:
            import pygame
        except ImportError:
            raise RenderingUnavailable(
                "rendering needs pygame, which is not installed; install it with "
                "`pip install 'idcontrol[render]'` (or `pip install pygame`)") from None
        self._pg = pygame  # drawing on a Surface needs no pygame.init() (which would also open audio)
        self.width, self.height = width, height
        self.surface = pygame.Surface((width, height))

    def clear(self):
        self.surface.fill((255, 255, 255))

    def line(self, a, b, color, width: int = 1):
        self._pg.draw.line(self.surface, color, (int(a[0]), int(a[1])), (int(b[0]), int(b[1])), width)

    def rect(self, x, y, w, h, color):
        self._pg.draw.rect(self.surface, color, self._pg.Rect(int(x), int(y), int(w), int(h)))

    def frame(self) -> np.ndarray:
        """The canvas as a (height, width, 3) uint8 array."""
        return np.transpose(np.array(self._pg.surfarray.pixels3d(self.surface)), (1, 0, 2)).copy()

    def close(self):
        self.surface = None

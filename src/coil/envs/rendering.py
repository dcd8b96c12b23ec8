"""Top-down drawing of coil's arenas with pygame-ce, imported only when a frame is asked for."""

from __future__ import annotations

import os

import numpy as np
from gymnasium.error import DependencyNotInstalled

BACKGROUND = (245, 245, 240)
WALL = (60, 60, 60)
GOAL_A = (215, 48, 39)  # red: the object that should act (A)
GOAL_B = (49, 54, 149)  # blue: the object it should interact with (B)
OTHER = (150, 150, 150)
AGENT = (20, 150, 70)


def import_pygame():
    """Import pygame-ce, with a clear error if the ``render`` extra is missing."""
    try:
        import pygame
    except ImportError as err:
        raise DependencyNotInstalled('rendering needs pygame-ce: pip install "coil[render]" (or pip install pygame-ce)') from err
    return pygame


class Canvas:
    """A square pygame surface that maps world coordinates [-half, half]^2 to pixels (y up)."""

    def __init__(self, arena_half: float, size: int, render_mode: str):
        self.pygame = import_pygame()
        self.arena_half = arena_half
        self.size = size
        self.scale = size / (2.0 * arena_half)
        self.render_mode = render_mode
        self.window = self.clock = None
        if render_mode == "human":
            self.pygame.init()
            self.pygame.display.init()
            self.window = self.pygame.display.set_mode((size, size))
            self.clock = self.pygame.time.Clock()
        else:
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
        self.surface = self.pygame.Surface((size, size))

    def px(self, x: float, y: float) -> tuple[int, int]:
        return int(round((x + self.arena_half) * self.scale)), int(round((self.arena_half - y) * self.scale))

    def clear(self) -> None:
        self.surface.fill(BACKGROUND)
        self.pygame.draw.rect(self.surface, WALL, (0, 0, self.size, self.size), width=3)

    def polygon(self, corners: np.ndarray, fill, outline=None, width: int = 3) -> None:
        points = [self.px(x, y) for x, y in corners]
        self.pygame.draw.polygon(self.surface, fill, points)
        if outline is not None:
            self.pygame.draw.polygon(self.surface, outline, points, width=width)

    def circle(self, x: float, y: float, radius: float, color, width: int = 0) -> None:
        self.pygame.draw.circle(self.surface, color, self.px(x, y), max(2, int(radius * self.scale)), width)

    def line(self, a, b, color, width: int = 2) -> None:
        self.pygame.draw.line(self.surface, color, self.px(*a), self.px(*b), width)

    def show(self, fps: int):
        """Return an (H, W, 3) uint8 frame for ``rgb_array``; draw to the window for ``human``."""
        if self.render_mode == "human":
            self.pygame.event.pump()
            self.window.blit(self.surface, (0, 0))
            self.pygame.display.flip()
            self.clock.tick(fps)
            return None
        return np.transpose(self.pygame.surfarray.array3d(self.surface), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.window is not None:
            self.pygame.display.quit()
            self.pygame.quit()
            self.window = None


def shade(color, level: int) -> tuple[int, int, int]:
    """Lighter for higher stack levels, so a stack reads as height in a top-down view."""
    t = min(0.6, 0.22 * level)
    return tuple(int(c + (255 - c) * t) for c in color)

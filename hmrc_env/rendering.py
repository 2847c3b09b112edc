"""Rendering of ``hmrc_v0`` with pygame (imported lazily: ``pip install -e ".[render]"`` from the checkout).

Without pygame the envs declare no render modes (:func:`render_modes`), so the upstream checkers
(Gymnasium's ``check_env``, PettingZoo's ``render_test``) test only what can be served, and asking
for a render mode raises one clear error.

A top view: the object (grey disc), the human (blue) with its force arrow, the robots (orange)
around the object with their force arrows, the human's reference ``x_d`` (blue tick), the
robots' reference ``x_d1`` (orange tick) and the target (green). In 3-D the first two axes are
drawn.
"""

from __future__ import annotations

import importlib.util
import os

import numpy as np

from hmrc_env.params import HMRCParams

WIDTH, HEIGHT = 640, 320
PX_PER_N, MAX_ARROW = 6.0, 120.0  # force arrows: 6 px per newton, at most 120 px
BLUE, ORANGE, GREY, GREEN, BLACK, WHITE = (
    (40, 90, 200),
    (230, 130, 20),
    (120, 120, 120),
    (30, 150, 60),
    (0, 0, 0),
    (255, 255, 255),
)


#: What the envs can render with pygame.
RENDER_MODES = ("human", "rgb_array")
INSTALL_HINT = 'rendering needs pygame: pip install -e ".[render]" (from the checkout)'


def pygame_available() -> bool:
    """Whether pygame can be imported (without importing it)."""
    try:
        return importlib.util.find_spec("pygame") is not None
    except (ImportError, ValueError):  # ValueError: sys.modules["pygame"] is None (import blocked)
        return False


def render_modes() -> list[str]:
    """The render modes this install can serve: both with pygame, none without."""
    return list(RENDER_MODES) if pygame_available() else []


def check_render_mode(render_mode: str | None) -> None:
    """``ValueError`` for an unknown render mode, ``ImportError`` (with the install hint) for a
    known one that this install cannot serve."""
    if render_mode is None:
        return
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode={render_mode!r} is invalid: expected None or one of {list(RENDER_MODES)}")
    if render_mode not in render_modes():
        raise ImportError(f"render_mode={render_mode!r}: {INSTALL_HINT}")


class Renderer:
    def __init__(self, params: HMRCParams, mode: str, fps: int) -> None:
        os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
        if mode == "rgb_array":  # headless: no display, no audio, so SDL has nothing to warn about
            os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
            os.environ.setdefault("SDL_AUDIODRIVER", "dummy")
        try:
            import pygame
        except ImportError as e:  # pragma: no cover - depends on the install
            raise ImportError(INSTALL_HINT) from e
        self.pg = pygame
        self.mode, self.fps, self.p = mode, fps, params
        if mode == "human":
            pygame.init()
            self.screen = pygame.display.set_mode((WIDTH, HEIGHT))
            pygame.display.set_caption("hmrc_v0")
        else:  # drawing on a Surface needs only the font module
            pygame.font.init()
            self.screen = pygame.Surface((WIDTH, HEIGHT))
        self.clock = pygame.time.Clock()
        self.font = pygame.font.Font(None, 20)
        span = np.abs(params.x_start - params.x_target).max() * 1.6 + 0.05
        self.scale = (WIDTH - 80) / (2 * span)
        self.origin = params.x_target

    def _px(self, pos: np.ndarray) -> tuple[int, int]:
        rel = np.zeros(2)
        rel[: min(2, pos.size)] = (pos - self.origin)[:2]
        return int(WIDTH / 2 + rel[0] * self.scale), int(HEIGHT / 2 - rel[1] * self.scale)

    def _arrow(self, start: tuple[int, int], force: np.ndarray, color: tuple[int, int, int]) -> None:
        f = np.zeros(2)
        f[: min(2, force.size)] = force[:2]
        vec = f * PX_PER_N
        n = np.linalg.norm(vec)
        if n > MAX_ARROW:  # long arrows are drawn at full length (saturating the drawing, not the force)
            vec *= MAX_ARROW / n
        end = (int(start[0] + vec[0]), int(start[1] - vec[1]))
        self.pg.draw.line(self.screen, color, start, end, 3)
        self.pg.draw.circle(self.screen, color, end, 4)

    def draw(self, x, x_d, x_d1, human_force, forces, t):
        pg = self.pg
        s = self.screen
        s.fill(WHITE)
        cx, cy = self._px(x)
        tx, _ = self._px(self.p.x_target)
        pg.draw.line(s, GREEN, (tx, 0), (tx, HEIGHT), 2)
        for ref, col in ((x_d, BLUE), (x_d1, ORANGE)):
            rx, ry = self._px(ref)
            pg.draw.line(s, col, (rx, ry - 40), (rx, ry + 40), 2)
        pg.draw.circle(s, GREY, (cx, cy), 28)
        hx, hy = cx - 42, cy
        pg.draw.rect(s, BLUE, pg.Rect(hx - 8, hy - 14, 16, 28))
        self._arrow((hx, hy), np.asarray(human_force), BLUE)
        n = len(forces)
        for i, f in enumerate(forces):
            ang = np.pi / 2 + np.pi * (i + 0.5) / n
            rx, ry = int(cx + 38 * np.cos(ang + np.pi)), int(cy - 38 * np.sin(ang + np.pi))
            pg.draw.circle(s, ORANGE, (rx, ry), 7)
            self._arrow((rx, ry), np.asarray(f), ORANGE)
        s.blit(self.font.render(f"t = {t:5.2f} s   x = {np.round(x, 4)} m", True, BLACK), (10, 10))
        legend = "blue: human and x_d   orange: robots and x_d1   green: target   arrows: 6 px/N"
        s.blit(self.font.render(legend, True, BLACK), (10, HEIGHT - 22))
        if self.mode == "human":
            pg.event.pump()
            pg.display.flip()
            self.clock.tick(self.fps)
            return None
        return np.transpose(pg.surfarray.array3d(s), (1, 0, 2)).copy()

    def close(self) -> None:
        if self.mode == "human":
            self.pg.display.quit()

"""Pre-screeners: which few database models are worth registering to an object.

All answer ``candidates(category, k, cloud=None) -> list of model ids``:

* :class:`OfflinePreScreener` (the default): no network, milliseconds. It ranks models by how well
  the extents of the object's visible part (height above the belt, and the two extents of its
  footprint) match each model's extents seen from a similar elevation (precomputed once per mesh by
  ray casting from 8 azimuths at several elevations, cached on disk), plus a penalty for models of an
  unrelated category (a small table of related categories: can ~ bottle ~ cup, box ~ block ~ sponge,
  fruit ~ ball, ...). Without a cloud it ranks by category alone.
* :class:`LLMPreScreener`: the paper's question to any OpenAI-compatible chat-completions endpoint
  over plain HTTP (GPT-4o, a local vLLM, Ollama or llama.cpp server); indices and names are pulled
  out of the free-text answer and matched to real ids; answers are cached on disk per (database,
  category, model); any failure logs a warning and falls back to the offline pre-screener.
* :class:`NoPreScreener`: the whole database (the paper's ablation).
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from beltgrasp.errors import ConfigError, ServiceUnavailableError
from beltgrasp.geometry.camera import PinholeIntrinsics
from beltgrasp.geometry.se3 import look_at
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.objects.model import ObjectModel
from beltgrasp.paths import cache_dir
from beltgrasp.perception.clouds import ObjectCloud
from beltgrasp.perception.raycast import raycast_depth

logger = logging.getLogger(__name__)

PAPER_PROMPT = (
    "Which objects in the {database} are likely to be similar to {category} in terms of robotic "
    "grasping? Please list the {k} most likely object names with their indices."
)

# Categories a detector may give, and the database categories that grasp alike.
RELATED_CATEGORIES: dict[str, tuple[str, ...]] = {
    "can": ("bottle", "cup", "pitcher", "marker"),
    "bottle": ("can", "pitcher", "cup"),
    "cup": ("can", "bowl", "pitcher", "bottle"),
    "pitcher": ("bottle", "cup", "can"),
    "bowl": ("cup", "plate"),
    "plate": ("bowl", "lid"),
    "lid": ("plate", "pan"),
    "pan": ("lid", "plate"),
    "box": ("block", "sponge"),
    "block": ("box", "sponge"),
    "sponge": ("box", "block"),
    "fruit": ("ball",),
    "ball": ("fruit",),
    "marker": ("utensil", "tool", "can"),
    "utensil": ("marker", "tool"),
    "tool": ("utensil", "marker", "padlock", "key"),
    "padlock": ("tool", "key"),
    "key": ("tool", "padlock"),
    "chain": ("tool",),
    "toy": ("block", "tool"),
}

# Other words for the same category (a real detector's vocabulary is open).
CATEGORY_SYNONYMS: dict[str, str] = {
    "tin": "can",
    "jar": "bottle",
    "cleanser": "bottle",
    "carton": "box",
    "package": "box",
    "cube": "block",
    "brick": "block",
    "mug": "cup",
    "glass": "cup",
    "apple": "fruit",
    "banana": "fruit",
    "orange": "fruit",
    "lemon": "fruit",
    "pear": "fruit",
    "peach": "fruit",
    "plum": "fruit",
    "strawberry": "fruit",
    "vegetable": "fruit",
    "skillet": "pan",
    "spoon": "utensil",
    "fork": "utensil",
    "knife": "utensil",
    "spatula": "utensil",
    "hammer": "tool",
    "wrench": "tool",
    "screwdriver": "tool",
    "drill": "tool",
    "clamp": "tool",
    "scissors": "tool",
    "pen": "marker",
}


def normalize_category(category: str) -> str:
    """Lower-case category with synonyms and plurals mapped to the table's names ("soup cans" -> "can")."""
    words = re.findall(r"[a-z]+", category.lower())
    for word in reversed(words):  # the head noun is usually last: "soup can", "cleanser bottle"
        for w in (
            word,
            word[:-1] if word.endswith("s") else word,
            word[:-2] if word.endswith("es") else word,
        ):
            if w in RELATED_CATEGORIES:
                return w
            if w in CATEGORY_SYNONYMS:
                return CATEGORY_SYNONYMS[w]
    return category.strip().lower()


def category_distance(category: str, model_category: str) -> float:
    """0 for the same category, 0.5 for a related one, 1 otherwise."""
    a, b = normalize_category(category), normalize_category(model_category)
    if a == b:
        return 0.0
    if b in RELATED_CATEGORIES.get(a, ()) or a in RELATED_CATEGORIES.get(b, ()):
        return 0.5
    return 1.0


@runtime_checkable
class PreScreener(Protocol):
    """Proposes the database models worth registering to an object."""

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """Up to ``k`` model ids, most promising first."""
        ...


class NoPreScreener:
    """Every model of the database (the paper's ablation without the pre-screen)."""

    def __init__(self, database: ObjectDatabase) -> None:
        self.database = database

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """All ids, whatever ``k`` is."""
        return list(self.database.ids())


# --- offline ----------------------------------------------------------------------------------------


def visible_extents(points_world: NDArray[np.float64], belt_z_m: float = 0.0) -> NDArray[np.float64]:
    """Shape descriptor (3,) of a visible surface: height above the belt, footprint major, minor extent.

    The footprint extents are the ranges of the x-y points along their principal axes, in metres.
    """
    p = np.asarray(points_world, dtype=float)
    height = float(p[:, 2].max() - belt_z_m)
    xy = p[:, :2] - p[:, :2].mean(axis=0)
    if len(xy) >= 3:
        _, v = np.linalg.eigh(xy.T @ xy)
        proj = xy @ v
        ext = np.sort(proj.max(axis=0) - proj.min(axis=0))[::-1]
    else:
        ext = np.zeros(2)
    return np.array([height, ext[0], ext[1]])


@dataclass(frozen=True)
class OfflineConfig:
    """Settings of the offline pre-screener.

    Attributes:
        elevations_deg: view elevations (above the horizontal) at which model extents are precomputed.
        azimuths: number of view azimuths per elevation.
        view_distance_m: distance of the virtual camera from the model's centre.
        category_weight: weight of the category distance (0, 0.5, 1) against the shape distance
            (sum of absolute log ratios of the three extents, after removing a common scale).
        size_weight: weight of the size distance (``|log scale|``): below 3, a similar shape of
            another size ranks above a different shape of the same size.
        max_scale_ratio: the largest size ratio the matcher rescales by; beyond it a model costs
            three times the excess on top.
        belt_z_m: height of the belt's top surface (the visible height is measured from it).
        disk_cache: keep the precomputed extents on disk.
    """

    elevations_deg: tuple[float, ...] = (20.0, 35.0, 50.0, 65.0, 80.0)
    azimuths: int = 8
    view_distance_m: float = 0.8
    category_weight: float = 0.3
    size_weight: float = 1.0
    max_scale_ratio: float = 1.6
    belt_z_m: float = 0.0
    disk_cache: bool = True


_VIEW_INTRINSICS = PinholeIntrinsics.from_fov(320, 240, math.radians(69.0), math.radians(42.0))
_EXTENTS_CACHE_VERSION = "vis-extents-v1"
_MEMORY_EXTENTS: dict[tuple[str, tuple[float, ...], int, float], NDArray[np.float64]] = {}


def model_view_extents(model: ObjectModel, config: OfflineConfig | None = None) -> NDArray[np.float64]:
    """Visible extents of a model standing upright, per elevation and azimuth: (n_elev, n_azim, 3).

    Computed by ray casting the canonical mesh into a virtual camera; cached in memory and on disk.
    """
    config = config or OfflineConfig()
    key = (model.mesh_hash, tuple(config.elevations_deg), config.azimuths, config.view_distance_m)
    cached = _MEMORY_EXTENTS.get(key)
    if cached is not None:
        return cached
    tag = hashlib.sha1(repr(key[1:]).encode()).hexdigest()[:8]
    path = cache_dir("prescreen_extents") / f"{model.mesh_hash}_{tag}_{_EXTENTS_CACHE_VERSION}.npy"
    if config.disk_cache and path.is_file():
        try:
            out = np.load(path)
            _MEMORY_EXTENTS[key] = out
            return out
        except (OSError, ValueError) as exc:
            logger.warning("ignoring unreadable extents cache %s: %s", path, exc)
    centre = np.asarray(model.mesh.bounds, dtype=float).mean(axis=0)
    out = np.zeros((len(config.elevations_deg), config.azimuths, 3))
    for i, elev in enumerate(np.radians(config.elevations_deg)):
        for j in range(config.azimuths):
            az = 2.0 * math.pi * j / config.azimuths
            d = np.array([math.cos(elev) * math.cos(az), math.cos(elev) * math.sin(az), math.sin(elev)])
            T_cam = look_at(centre + config.view_distance_m * d, centre)
            render = raycast_depth(model.mesh, np.eye(4), _VIEW_INTRINSICS, T_cam)
            if render is None or not render.hit.any():
                continue
            depth = render.full_image((_VIEW_INTRINSICS.height_px, _VIEW_INTRINSICS.width_px))
            pts = _VIEW_INTRINSICS.backproject(depth)
            pts_world = pts @ T_cam[:3, :3].T + T_cam[:3, 3]
            out[i, j] = visible_extents(pts_world, 0.0)
    if config.disk_cache:
        try:
            tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
            np.save(tmp, out)
            tmp.replace(path)
        except OSError as exc:
            logger.warning("cannot write extents cache %s: %s", path, exc)
    _MEMORY_EXTENTS[key] = out
    return out


@dataclass(frozen=True)
class SizeFit:
    """How a model's visible extents compare with an observed object's, at the best view azimuth.

    Attributes:
        scale: the uniform factor that brings the model to the object's size (object / model), the
            geometric mean of the three extent ratios.
        shape_distance: sum of absolute log ratios of the extents after removing that scale
            (0: the same proportions).
        size_distance: ``|log scale|`` (0: the same size).
    """

    scale: float
    shape_distance: float
    size_distance: float


def size_fit(cloud: ObjectCloud, model: ObjectModel, config: OfflineConfig | None = None) -> SizeFit:
    """Compare the object's visible extents with the model's seen from the same elevation.

    Of the precomputed view azimuths, the one with the smallest scale-free shape distance is used.
    """
    c = config or OfflineConfig()
    observed = np.log(np.maximum(visible_extents(cloud.points_world, c.belt_z_m), 1e-3))
    centre = cloud.points_world.mean(axis=0)
    view = cloud.camera_position_world - centre
    elevation = math.degrees(math.atan2(view[2], float(np.linalg.norm(view[:2]))))
    table = model_view_extents(model, c)
    i = int(np.argmin(np.abs(np.asarray(c.elevations_deg) - elevation)))
    r = observed[None, :] - np.log(np.maximum(table[i], 1e-3))  # (azimuths, 3) log ratios
    log_scale = r.mean(axis=1)
    shape = np.abs(r - log_scale[:, None]).sum(axis=1)
    j = int(np.argmin(shape))
    return SizeFit(float(np.exp(log_scale[j])), float(shape[j]), float(abs(log_scale[j])))


class OfflinePreScreener:
    """Category table plus visible-extent matching; no network, no model download.

    The cost of a model is ``category_weight * category distance + shape distance + size_weight *
    size distance`` (:class:`SizeFit`), plus three times the part of the size distance beyond
    ``max_scale_ratio``, because the matcher does not rescale that far.

    Args:
        database: the models to choose from.
        config: settings.
    """

    def __init__(self, database: ObjectDatabase, config: OfflineConfig | None = None) -> None:
        self.database = database
        self.config = config or OfflineConfig()

    def _shape_cost(self, cloud: ObjectCloud, model_id: str) -> float:
        c = self.config
        fit = size_fit(cloud, self.database.get(model_id), c)
        excess = max(0.0, fit.size_distance - math.log(c.max_scale_ratio))
        return fit.shape_distance + c.size_weight * fit.size_distance + 3.0 * excess

    def scores(self, category: str, cloud: ObjectCloud | None = None) -> dict[str, float]:
        """Cost per model id (lower is more similar)."""
        out = {}
        for model_id in self.database.ids():
            cost = self.config.category_weight * category_distance(
                category, self.database.category_of(model_id)
            )
            if cloud is not None:
                cost += self._shape_cost(cloud, model_id)
            out[model_id] = cost
        return out

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """The ``k`` lowest-cost ids (ties in id order)."""
        scores = self.scores(category, cloud)
        return sorted(scores, key=lambda i: (scores[i], i))[: max(k, 0)]


# --- LLM --------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class LLMConfig:
    """An OpenAI-compatible chat-completions endpoint.

    Attributes:
        url: base URL ("https://api.openai.com/v1", "http://127.0.0.1:11434/v1") or the full
            ``.../chat/completions`` URL.
        model: model name sent in the request.
        api_key_env: environment variable holding the API key (no header is sent when it is unset,
            as local servers need none).
        timeout_s: socket timeout of the request.
        temperature: sampling temperature.
        list_database: send the database's ids in a system message (helps models that do not know
            the database by heart; the paper's GPT-4o knew YCB).
        disk_cache: cache answers on disk per (database, category, model).
    """

    url: str = "https://api.openai.com/v1"
    model: str = "gpt-4o"
    api_key_env: str = "OPENAI_API_KEY"
    timeout_s: float = 20.0
    temperature: float = 0.0
    list_database: bool = True
    disk_cache: bool = True


def extract_model_ids(text: str, database_ids: Sequence[str]) -> list[str]:
    """Database ids mentioned in free text, in order of first mention.

    Recognised: full ids ("005_tomato_soup_can"), zero-padded indices ("005", "063-b"), short indices
    after a marker ("index 5", "#5", "No. 5"), and names with spaces, underscores or hyphens
    ("tomato soup can", "Tomato-Soup-Can", plural "cans"). List numbering ("1.", "2)") is not an index.
    """
    ids = list(database_ids)
    by_index: dict[str, list[str]] = {}
    for i in ids:
        m = re.match(r"^(\d{1,3})(-[a-z])?_", i)
        if m:
            by_index.setdefault(m.group(1).zfill(3) + (m.group(2) or ""), []).append(i)
            by_index.setdefault(m.group(1).zfill(3), []).append(i)
    hits: list[tuple[int, int, str]] = []  # (start, -length, id)
    lower = text.lower()
    for m in re.finditer(r"(?<![\w.-])(\d{3})(-[a-z])?_([a-z][a-z0-9_]*)", lower):
        full = m.group(0)
        exact = [i for i in ids if i.lower() == full or full.startswith(i.lower())]
        if exact:
            hits.append((m.start(), -len(m.group(0)), max(exact, key=len)))
            continue
        idx = m.group(1) + (m.group(2) or "")
        if idx in by_index:
            hits.append((m.start(), -len(m.group(0)), by_index[idx][0]))
    for m in re.finditer(r"(?<![\w.-])(\d{3})(-[a-z])?(?![\w]|\.\d)", lower):
        idx = m.group(1) + (m.group(2) or "")
        if idx in by_index:
            hits.append((m.start(), -len(m.group(0)), by_index[idx][0]))
    for m in re.finditer(r"(?:index|idx|no\.|number|#)\s*:?\s*(\d{1,3})(-[a-z])?\b", lower):
        idx = m.group(1).zfill(3) + (m.group(2) or "")
        if idx in by_index:
            hits.append((m.start(), -len(m.group(0)), by_index[idx][0]))
    for i in ids:
        name = i.split("_", 1)[-1] if re.match(r"^\d{1,3}(-[a-z])?_", i) else i
        words = [re.escape(w) for w in re.split(r"[_\s-]+", name.lower()) if w]
        if not words:
            continue
        pattern = r"(?<![a-z0-9])" + r"[\s_-]*".join(words) + r"(?:e?s)?(?![a-z0-9])"
        for m in re.finditer(pattern, lower):
            hits.append((m.start(), -len(m.group(0)), i))
    # Longest match first at each position; a shorter name inside a longer match is not a mention.
    hits.sort()
    out: list[str] = []
    covered_until = -1
    for start, neg_len, model_id in hits:
        end = start - neg_len
        if start < covered_until and end <= covered_until:
            continue
        covered_until = max(covered_until, end)
        if model_id not in out:
            out.append(model_id)
    return out


class LLMPreScreener:
    """The paper's LLM pre-screen over plain HTTP, with the offline pre-screener as fallback.

    Args:
        database: the models to choose from.
        config: the endpoint.
        fallback: used on any failure (default: an :class:`OfflinePreScreener` of ``database``).
    """

    def __init__(
        self,
        database: ObjectDatabase,
        config: LLMConfig | None = None,
        fallback: PreScreener | None = None,
    ) -> None:
        self.database = database
        self.config = config or LLMConfig()
        self.fallback = fallback or OfflinePreScreener(database)
        self.last_source = ""
        """Where the last answer came from: "llm", "cache" or "fallback"."""

    @property
    def endpoint(self) -> str:
        """The full chat-completions URL."""
        url = self.config.url.rstrip("/")
        return url if url.endswith("/chat/completions") else url + "/chat/completions"

    def prompt(self, category: str, k: int) -> str:
        """The paper's question with the database name, category and k filled in."""
        return PAPER_PROMPT.format(database=self.database.name, category=category, k=k)

    def _cache_path(self, category: str, k: int) -> os.PathLike[str]:
        ids_hash = hashlib.sha1("\n".join(self.database.ids()).encode()).hexdigest()[:10]
        slug = re.sub(r"[^a-z0-9]+", "-", f"{self.database.name}_{category}_{self.config.model}_{k}".lower())
        return cache_dir("llm_prescreen") / f"{slug}_{ids_hash}.json"

    def ask(self, category: str, k: int) -> str:
        """The model's raw answer text.

        Raises:
            ServiceUnavailableError: no answer within the timeout, an HTTP error, or a reply that is not
                a chat completion.
        """
        messages = []
        if self.config.list_database:
            messages.append(
                {
                    "role": "system",
                    "content": f"The {self.database.name} holds these objects (index_name): "
                    + ", ".join(self.database.ids()),
                }
            )
        messages.append({"role": "user", "content": self.prompt(category, k)})
        body = json.dumps(
            {"model": self.config.model, "messages": messages, "temperature": self.config.temperature}
        ).encode()
        headers = {"Content-Type": "application/json"}
        key = os.environ.get(self.config.api_key_env)
        if key:
            headers["Authorization"] = f"Bearer {key}"
        request = urllib.request.Request(self.endpoint, data=body, headers=headers, method="POST")
        try:
            with urllib.request.urlopen(request, timeout=self.config.timeout_s) as response:
                payload = json.loads(response.read().decode("utf-8", errors="replace"))
        except urllib.error.HTTPError as exc:
            raise ServiceUnavailableError(f"LLM endpoint {self.endpoint} answered HTTP {exc.code}") from exc
        except (urllib.error.URLError, TimeoutError, OSError) as exc:
            raise ServiceUnavailableError(f"LLM endpoint {self.endpoint} did not answer: {exc}") from exc
        except (json.JSONDecodeError, UnicodeDecodeError) as exc:
            raise ServiceUnavailableError(f"LLM endpoint {self.endpoint} sent no JSON: {exc}") from exc
        try:
            content = payload["choices"][0]["message"]["content"]
        except (KeyError, IndexError, TypeError) as exc:
            raise ServiceUnavailableError(
                f"LLM endpoint {self.endpoint} sent no chat completion: {str(payload)[:200]}"
            ) from exc
        if not isinstance(content, str):
            raise ServiceUnavailableError(f"LLM endpoint {self.endpoint} sent non-text content")
        return content

    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        """Ids from the model's answer (cached), or the fallback's with a warning when that fails."""
        path = self._cache_path(category, k)
        if self.config.disk_cache and os.path.isfile(path):
            try:
                with open(path, encoding="utf-8") as f:
                    ids = [i for i in json.load(f)["ids"] if i in self.database]
                if ids:
                    self.last_source = "cache"
                    return ids[:k]
            except (OSError, ValueError, KeyError, TypeError) as exc:
                logger.warning("ignoring unreadable LLM cache %s: %s", path, exc)
        t0 = time.perf_counter()
        try:
            text = self.ask(category, k)
            ids = extract_model_ids(text, self.database.ids())
            if not ids:
                raise ServiceUnavailableError(
                    f"the LLM's answer names no object of the {self.database.name}: {text[:200]!r}"
                )
        except ServiceUnavailableError as exc:
            logger.warning("LLM pre-screen failed (%s); using the offline pre-screener", exc)
            self.last_source = "fallback"
            return self.fallback.candidates(category, k, cloud)
        logger.debug("LLM pre-screen for '%s' took %.2f s: %s", category, time.perf_counter() - t0, ids)
        if self.config.disk_cache:
            try:
                tmp = f"{path}.{os.getpid()}.tmp"
                with open(tmp, "w", encoding="utf-8") as f:
                    json.dump({"category": category, "answer": text, "ids": ids}, f, indent=1)
                os.replace(tmp, path)
            except OSError as exc:
                logger.warning("cannot write LLM cache %s: %s", path, exc)
        self.last_source = "llm"
        return ids[:k]


# --- factory ----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class PrescreenConfig:
    """Which pre-screener, and its settings.

    Attributes:
        kind: "offline", "llm" or "none".
        k: candidates per object (the paper asks for 5; 10 keeps match quality near the exhaustive
            limit at about 5x less time, DESIGN.md; 5 keeps the frame-to-motion latency within
            issue 8's 2 s budget, see ``MatchConfig.k``).
        offline: offline pre-screener settings (also the LLM's fallback).
        llm: LLM endpoint settings.
    """

    kind: str = "offline"
    k: int = 5
    offline: OfflineConfig = field(default_factory=OfflineConfig)
    llm: LLMConfig = field(default_factory=LLMConfig)


PRESCREEN_KINDS = ("offline", "llm", "none")


def make_prescreener(
    kind: str, database: ObjectDatabase, config: PrescreenConfig | None = None
) -> PreScreener:
    """A pre-screener by name ("offline", "llm" or "none").

    Raises:
        ConfigError: unknown kind.
    """
    config = config or PrescreenConfig()
    if kind == "offline":
        return OfflinePreScreener(database, config.offline)
    if kind == "llm":
        return LLMPreScreener(database, config.llm, OfflinePreScreener(database, config.offline))
    if kind == "none":
        return NoPreScreener(database)
    raise ConfigError(f"unknown pre-screener '{kind}'; choose one of {', '.join(PRESCREEN_KINDS)}")

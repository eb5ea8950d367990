"""The paper's LLM pre-screener of similarity matching (step 2 of the method), with its fallback.

The paper's question to any OpenAI-compatible chat-completions endpoint over plain HTTP (GPT-4o, a
local vLLM, Ollama or llama.cpp server); indices and names are pulled out of the free-text answer and
matched to real ids (:func:`extract_model_ids`); answers are cached on disk per (database, category,
model); any failure logs a warning and falls back to the offline pre-screener
(:class:`~beltgrasp.matching.prescreen_offline.OfflinePreScreener`).

As in the paper, the category is honoured by asking about it: the model names the database objects
similar to it, and they are used as named, whatever their category in the database (the matcher
records a reference of another category as a fallback). An object of category "unknown" is not asked
about, as a question about it names nothing; the offline pre-screener ranks it by shape.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import re
import time
import urllib.error
import urllib.request
from collections.abc import Sequence
from dataclasses import dataclass

from beltgrasp.errors import ServiceUnavailableError
from beltgrasp.matching.prescreen_interface import PreScreener
from beltgrasp.objects.categories import is_unknown_category
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.paths import cache_dir
from beltgrasp.perception.clouds import ObjectCloud

logger = logging.getLogger(__name__)

PAPER_PROMPT = (
    "Which objects in the {database} are likely to be similar to {category} in terms of robotic "
    "grasping? Please list the {k} most likely object names with their indices."
)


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
        fallback: used on any failure (:func:`beltgrasp.matching.prescreen.make_prescreener` gives
            the offline pre-screener of the same database).
    """

    def __init__(
        self,
        database: ObjectDatabase,
        config: LLMConfig | None,
        fallback: PreScreener,
    ) -> None:
        self.database = database
        self.config = config or LLMConfig()
        self.fallback = fallback
        self.last_source = ""
        """Where the last answer came from: "llm", "cache", "fallback" (the endpoint failed) or
        "shape" (an object of unknown category, ranked by the fallback by shape)."""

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
        """Ids from the model's answer (cached), or the fallback's with a warning when that fails.

        An unknown category goes to the fallback at once, without a warning: there is nothing to ask.
        """
        if is_unknown_category(category):
            self.last_source = "shape"
            return self.fallback.candidates(category, k, cloud)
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

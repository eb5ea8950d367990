"""Pre-screeners: the LLM one against a real chat-completions server on 127.0.0.1, offline, none."""

from __future__ import annotations

import json
import logging
import threading
import time
from collections.abc import Iterator
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np
import pytest

from beltgrasp.errors import ConfigError
from beltgrasp.matching.prescreen import make_prescreener
from beltgrasp.matching.prescreen_categories import category_distance, normalize_category
from beltgrasp.matching.prescreen_interface import NoPreScreener, PreScreener
from beltgrasp.matching.prescreen_llm import LLMConfig, LLMPreScreener, extract_model_ids
from beltgrasp.matching.prescreen_offline import OfflinePreScreener, size_fit
from beltgrasp.objects import open_database
from beltgrasp.objects.database import ObjectDatabase
from beltgrasp.perception.clouds import ObjectCloud
from beltgrasp.perception.segmentation import Detection

YCB_LIKE_IDS = (
    "002_master_chef_can",
    "005_tomato_soup_can",
    "006_mustard_bottle",
    "007_tuna_fish_can",
    "010_potted_meat_can",
    "040_large_marker",
    "063-a_marbles",
    "063-b_marbles",
)


class _Server:
    """A chat-completions server whose next reply the test sets: (status, body or None to hang)."""

    def __init__(self) -> None:
        self.reply: tuple[int, str] = (200, "")
        self.hang_s = 0.0
        self.requests: list[dict] = []
        server = self

        class Handler(BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                length = int(self.headers.get("Content-Length", 0))
                server.requests.append({"path": self.path, "body": json.loads(self.rfile.read(length))})
                if server.hang_s:
                    time.sleep(server.hang_s)
                status, content = server.reply
                if status == 200:
                    data = json.dumps(
                        {
                            "id": "x",
                            "object": "chat.completion",
                            "choices": [{"index": 0, "message": {"role": "assistant", "content": content}}],
                        }
                    ).encode()
                else:
                    data = content.encode()
                try:
                    self.send_response(status)
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(data)))
                    self.end_headers()
                    self.wfile.write(data)
                except (BrokenPipeError, ConnectionResetError):
                    pass

            def log_message(self, *args: object) -> None:
                pass

        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.httpd.daemon_threads = True
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)
        self.thread.start()

    @property
    def url(self) -> str:
        return f"http://127.0.0.1:{self.httpd.server_address[1]}/v1"

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture
def server() -> Iterator[_Server]:
    s = _Server()
    yield s
    s.close()


@pytest.fixture(scope="module")
def database() -> ObjectDatabase:
    return open_database("builtin")


class _FixedFallback:
    def candidates(self, category: str, k: int, cloud: ObjectCloud | None = None) -> list[str]:
        return ["fallback"][:k]


def _llm(database: ObjectDatabase, server: _Server, timeout_s: float = 1.0) -> LLMPreScreener:
    return LLMPreScreener(
        database, LLMConfig(url=server.url, model="test", timeout_s=timeout_s), _FixedFallback()
    )


def test_paper_prompt_and_request(database: ObjectDatabase, server: _Server, isolated_cache) -> None:
    server.reply = (200, "1. 005_tomato_soup_can\n2. 002_master_chef_can")
    llm = _llm(database, server)
    assert llm.candidates("can", 5) == ["005_tomato_soup_can", "002_master_chef_can"]
    assert llm.last_source == "llm"
    req = server.requests[-1]
    assert req["path"] == "/v1/chat/completions"
    assert req["body"]["model"] == "test"
    user = req["body"]["messages"][-1]["content"]
    assert user == (
        f"Which objects in the {database.name} are likely to be similar to can in terms of robotic "
        "grasping? Please list the 5 most likely object names with their indices."
    )


def test_answer_in_prose_with_names_and_indices(
    database: ObjectDatabase, server: _Server, isolated_cache
) -> None:
    server.reply = (
        200,
        "Good candidates are the Tomato Soup Can (005), the master chef can, index 7 (tuna) and maybe "
        "the mustard bottle. I would list 5 objects but these are the best.",
    )
    ids = _llm(database, server).candidates("can", 5)
    assert ids == ["005_tomato_soup_can", "002_master_chef_can", "007_tuna_fish_can", "006_mustard_bottle"]


def test_unknown_names_are_ignored(database: ObjectDatabase, server: _Server, isolated_cache) -> None:
    server.reply = (200, "1. 999_unobtainium_can\n2. Coke can\n3. 010_potted_meat_can")
    assert _llm(database, server).candidates("can", 5) == ["010_potted_meat_can"]


@pytest.mark.parametrize(
    "reply",
    [
        (200, "I'm sorry, I cannot help with that."),
        (200, "\x00\x01 #### ???"),
        (500, "internal error"),
    ],
    ids=["no-object", "garbage", "http-500"],
)
def test_failures_fall_back_with_a_warning(
    database: ObjectDatabase, server: _Server, isolated_cache, caplog, reply: tuple[int, str]
) -> None:
    server.reply = reply
    llm = _llm(database, server)
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.prescreen_llm"):
        assert llm.candidates("can", 5) == ["fallback"]
    assert llm.last_source == "fallback"
    assert any("offline pre-screener" in r.getMessage() for r in caplog.records)


def test_non_json_body_falls_back(database: ObjectDatabase, server: _Server, isolated_cache, caplog) -> None:
    server.reply = (201, "<html>not json</html>")
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.prescreen_llm"):
        assert _llm(database, server).candidates("box", 5) == ["fallback"]
    assert caplog.records


def test_hang_past_the_timeout_falls_back(
    database: ObjectDatabase, server: _Server, isolated_cache, caplog
) -> None:
    server.reply = (200, "005_tomato_soup_can")
    server.hang_s = 3.0
    t0 = time.perf_counter()
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.prescreen_llm"):
        assert _llm(database, server, timeout_s=1.0).candidates("can", 5) == ["fallback"]
    assert time.perf_counter() - t0 < 2.5
    assert any("did not answer" in r.getMessage() for r in caplog.records)


def test_unknown_category_is_not_asked_about(
    database: ObjectDatabase, server: _Server, isolated_cache, caplog
) -> None:
    """An object nobody could name goes to the offline pre-screener (shape) without a request or a
    warning; a named one is still asked about."""
    server.reply = (200, "005_tomato_soup_can")
    llm = _llm(database, server)
    with caplog.at_level(logging.WARNING, logger="beltgrasp.matching.prescreen_llm"):
        assert llm.candidates("unknown", 5) == ["fallback"]
        assert llm.candidates("object", 5) == ["fallback"]
    assert llm.last_source == "shape"
    assert server.requests == [] and not caplog.records
    assert llm.candidates("can", 5) == ["005_tomato_soup_can"]
    assert len(server.requests) == 1


def test_unreachable_endpoint_falls_back(database: ObjectDatabase, isolated_cache, caplog) -> None:
    llm = LLMPreScreener(database, LLMConfig(url="http://127.0.0.1:9/v1", timeout_s=1.0), _FixedFallback())
    with caplog.at_level(logging.WARNING):
        assert llm.candidates("can", 3) == ["fallback"]


def test_answers_are_cached_per_database_and_category(
    database: ObjectDatabase, server: _Server, isolated_cache
) -> None:
    server.reply = (200, "005_tomato_soup_can, 007_tuna_fish_can")
    llm = _llm(database, server)
    assert llm.candidates("can", 5) == ["005_tomato_soup_can", "007_tuna_fish_can"]
    n = len(server.requests)
    server.reply = (500, "down")
    assert llm.candidates("can", 5) == ["005_tomato_soup_can", "007_tuna_fish_can"]
    assert llm.last_source == "cache"
    assert len(server.requests) == n
    assert list(isolated_cache.rglob("*.json"))
    # Another category is not answered from that cache.
    assert llm.candidates("box", 5) == ["fallback"]


def test_extraction_variants() -> None:
    ids = YCB_LIKE_IDS
    assert extract_model_ids("005_tomato_soup_can and 002", ids) == [
        "005_tomato_soup_can",
        "002_master_chef_can",
    ]
    assert extract_model_ids("1. Tomato soup can\n2. tuna-fish-can\n3. large markers", ids) == [
        "005_tomato_soup_can",
        "007_tuna_fish_can",
        "040_large_marker",
    ]
    assert extract_model_ids("#10 and No. 6", ids) == ["010_potted_meat_can", "006_mustard_bottle"]
    assert extract_model_ids("063-b_marbles", ids) == ["063-b_marbles"]
    # List numbers and sizes are not indices; nonsense gives nothing.
    assert extract_model_ids("1. foo\n2. bar 5 cm, 3.005 kg", ids) == []
    assert extract_model_ids("", ids) == []


def test_category_table() -> None:
    assert normalize_category("Soup Cans") == "can"
    assert normalize_category("mug") == "cup"
    assert category_distance("can", "can") == 0.0
    assert category_distance("can", "bottle") == 0.5
    assert category_distance("can", "fruit") == 1.0


def _box_cloud(extents: tuple[float, float, float], rng: np.random.Generator) -> ObjectCloud:
    """Points of the visible top and two sides of an upright box on the belt, seen from above-front."""
    ex, ey, ez = extents
    n = 600
    top = np.column_stack([rng.uniform(-ex / 2, ex / 2, n), rng.uniform(-ey / 2, ey / 2, n), np.full(n, ez)])
    front = np.column_stack([np.full(n, ex / 2), rng.uniform(-ey / 2, ey / 2, n), rng.uniform(0, ez, n)])
    side = np.column_stack([rng.uniform(-ex / 2, ex / 2, n), np.full(n, -ey / 2), rng.uniform(0, ez, n)])
    pts = np.vstack([top, front, side]) + np.array([-1.2, 0.5, 0.0])
    det = Detection(np.zeros((2, 2), dtype=bool), "box", 0.9, (0, 0, 1, 1))
    return ObjectCloud(
        pts, np.tile([0.0, 0.0, 1.0], (len(pts), 1)), det, 1.0, np.array([-0.55, 0.2, 0.6]), len(pts)
    )


def test_offline_uses_size_and_category(database: ObjectDatabase, isolated_cache) -> None:
    pre = OfflinePreScreener(database, belt_z_m=0.0)
    assert isinstance(pre, PreScreener)
    t0 = time.perf_counter()
    by_category = pre.candidates("can", 4)
    assert len(by_category) == 4
    assert all(database.category_of(i) == "can" for i in by_category)
    # A cloud shaped like the sugar box (0.094 x 0.049 x 0.176) puts it first among boxes.
    cloud = _box_cloud((0.094, 0.049, 0.176), np.random.default_rng(0))
    ids = pre.candidates("box", 5, cloud)
    assert ids[0] == "004_sugar_box", ids
    t0 = time.perf_counter()
    pre.candidates("box", 5, cloud)
    assert time.perf_counter() - t0 < 0.1  # milliseconds once the extents are precomputed


def test_size_fit_finds_the_scale_of_a_similar_shape(database: ObjectDatabase, isolated_cache) -> None:
    """A box shaped like the sugar box but 1.3 times its size: same proportions, scale about 1.3; and
    the offline pre-screen still proposes the sugar box among its five."""
    sugar = database.get("004_sugar_box")
    cloud = _box_cloud((0.094 * 1.3, 0.049 * 1.3, 0.176 * 1.3), np.random.default_rng(1))
    fit = size_fit(cloud, sugar, belt_z_m=0.0)
    assert fit.scale == pytest.approx(1.3, rel=0.1)
    assert fit.size_distance == pytest.approx(abs(np.log(fit.scale)))
    same = size_fit(_box_cloud((0.094, 0.049, 0.176), np.random.default_rng(1)), sugar, belt_z_m=0.0)
    assert same.scale == pytest.approx(1.0, rel=0.1)
    assert fit.shape_distance == pytest.approx(same.shape_distance, abs=0.1)  # the scale is removed
    assert "004_sugar_box" in OfflinePreScreener(database, belt_z_m=0.0).candidates("box", 5, cloud)


def test_none_and_factory(database: ObjectDatabase) -> None:
    assert NoPreScreener(database).candidates("can", 5) == list(database.ids())
    assert isinstance(make_prescreener("offline", database, belt_z_m=0.0), OfflinePreScreener)
    assert isinstance(make_prescreener("llm", database, belt_z_m=0.0), LLMPreScreener)
    assert isinstance(make_prescreener("none", database, belt_z_m=0.0), NoPreScreener)
    with pytest.raises(ConfigError):
        make_prescreener("oracle", database, belt_z_m=0.0)

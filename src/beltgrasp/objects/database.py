"""Object databases: a named, lazily loaded collection of :class:`ObjectModel` keyed by model id.

Two kinds ship with beltgrasp: the built-in parametric database (``"builtin"``, no files needed) and a
YCB folder in the official layout (``<root>/<name>/google_16k/textured.obj``). Every command that uses
a database takes ``--database builtin|DIR``; :func:`open_database` turns that string into a database.

A database is read-only. :meth:`ObjectDatabase.without` gives a view that leaves some models out, for
leave-one-out experiments and for user objects that must not be matched against themselves.
"""

from __future__ import annotations

import abc
import difflib
import logging
from collections.abc import Iterable, Iterator

from beltgrasp.errors import InputDataError
from beltgrasp.objects.model import ObjectModel

logger = logging.getLogger(__name__)

BUILTIN_SPEC = "builtin"
YCB_AUTO_SPEC = "ycb"


class ObjectDatabase(abc.ABC):
    """A read-only collection of object models.

    Subclasses implement :meth:`ids` and :meth:`_load`; everything else is shared. Loading is lazy:
    a model is built or read on its first :meth:`get` and kept in memory afterwards. Preparing the
    database before the belt starts (:func:`beltgrasp.pipeline.prepare.prepare_database`) loads them
    all, so that no object pays for it on the world clock.
    """

    def __init__(self) -> None:
        self._cache: dict[str, ObjectModel] = {}
        self._sources: dict[str, str] = {}

    @property
    @abc.abstractmethod
    def name(self) -> str:
        """Name of the database as the paper's prompt uses it ("Which objects in the {name} ...")."""

    @abc.abstractmethod
    def ids(self) -> tuple[str, ...]:
        """All model ids, sorted."""

    @abc.abstractmethod
    def _load(self, model_id: str) -> ObjectModel:
        """Build or read one model; ``model_id`` is known to be in :meth:`ids`."""

    def category_of(self, model_id: str) -> str:
        """Category of a model; subclasses may answer without loading the mesh."""
        return self.get(model_id).category

    def get(self, model_id: str) -> ObjectModel:
        """The model with this id (loaded on first use, then cached).

        Raises:
            InputDataError: the id is not in the database (the message lists near matches), or its
                files are missing or broken.
        """
        self._check_known(model_id)
        model = self._cache.get(model_id)
        if model is None:
            model = self._load(model_id)
            self._cache[model_id] = model
        return model

    def is_loaded(self, model_id: str) -> bool:
        """Whether the model is already in memory (a :meth:`get` costs nothing)."""
        return model_id in self._cache

    def load_source(self, model_id: str) -> str:
        """How the loaded model was obtained: "disk" (read from a cache of loaded models) or
        "computed" (built or parsed from its files); "computed" for a model not loaded yet."""
        return self._sources.get(model_id, "computed")

    def _check_known(self, model_id: str) -> None:
        ids = self.ids()
        if model_id in ids:
            return
        near = difflib.get_close_matches(model_id, ids, n=5, cutoff=0.4)
        if not near:
            # Ids carry a numeric prefix ("005_tomato_soup_can"); match the part after it too.
            by_suffix = {i.split("_", 1)[-1]: i for i in ids}
            near = [by_suffix[s] for s in difflib.get_close_matches(model_id, list(by_suffix), n=5)]
        hint = f" Near matches: {', '.join(near)}." if near else ""
        raise InputDataError(
            f"object '{model_id}' is not in the database '{self.name}' ({len(ids)} models).{hint} "
            "List the ids with ObjectDatabase.ids()."
        )

    def __contains__(self, model_id: object) -> bool:
        return isinstance(model_id, str) and model_id in self.ids()

    def __iter__(self) -> Iterator[ObjectModel]:
        """All models in id order; a model whose files are broken is skipped with a warning."""
        for model_id in self.ids():
            try:
                yield self.get(model_id)
            except InputDataError as exc:
                logger.warning("skipping object '%s' of database '%s': %s", model_id, self.name, exc)

    def __len__(self) -> int:
        """Number of ids listed (iteration may yield fewer when some items are broken)."""
        return len(self.ids())

    def with_category(self, category: str) -> tuple[str, ...]:
        """Ids of the models of one category."""
        return tuple(i for i in self.ids() if self.category_of(i) == category)

    def without(self, model_ids: Iterable[str]) -> ObjectDatabase:
        """A view of this database without some models (sharing its loaded models).

        Raises:
            InputDataError: one of the ids is not in this database.
        """
        excluded = frozenset(model_ids)
        for model_id in sorted(excluded):
            self._check_known(model_id)
        return _ExcludingDatabase(self, excluded)

    def __repr__(self) -> str:
        return f"{type(self).__name__}(name={self.name!r}, models={len(self)})"


class _ExcludingDatabase(ObjectDatabase):
    """A view on another database that hides some of its ids."""

    def __init__(self, base: ObjectDatabase, excluded: frozenset[str]) -> None:
        super().__init__()
        # Chains of exclusions collapse onto the original database.
        if isinstance(base, _ExcludingDatabase):
            excluded = excluded | base.excluded
            base = base.base
        self.base: ObjectDatabase = base
        self.excluded: frozenset[str] = excluded

    @property
    def name(self) -> str:
        return self.base.name

    def ids(self) -> tuple[str, ...]:
        return tuple(i for i in self.base.ids() if i not in self.excluded)

    def _load(self, model_id: str) -> ObjectModel:
        return self.base.get(model_id)

    def is_loaded(self, model_id: str) -> bool:
        return self.base.is_loaded(model_id)

    def load_source(self, model_id: str) -> str:
        return self.base.load_source(model_id)

    def category_of(self, model_id: str) -> str:
        self._check_known(model_id)
        return self.base.category_of(model_id)

    def __repr__(self) -> str:
        return f"{self.base!r}.without({sorted(self.excluded)!r})"

"""The data sources laserline reads, one entry each: the axis the project grows along.

A source is a folder ``laserline/sources/<name>/`` (reader, sample maker, options, prep, and
``cli.py`` with its commands in ``COMMANDS``) plus one line here. The CLI registers every
source's commands from this table; the prep job names a record set's dataset from it, and
readers of records (evaluate, obstacles) look up how a dataset is scored and whether its laser
was simulated. Nothing here is imported from the sources' folders: the table is plain data.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import LaserlineError

__all__ = ["Source", "SOURCES", "source", "by_dataset", "cli_modules"]


@dataclass(frozen=True)
class Source:
    """name: the folder under laserline/sources/; dataset: what its manifests say they hold;
    protocol: how its records are scored (evaluation.metrics: "nyu" = Eigen crop, 10 m cap;
    "kitti" = Garg crop, 80 m cap); simulated_laser: whether its laser is simulated from the depth
    (so a height sweep or obstacle run can mount one anywhere) or a real one; cli: whether its
    folder has a cli.py (nyu_raw's frames are prepared by prep-nyu --raw)."""

    name: str
    dataset: str
    protocol: str
    simulated_laser: bool
    cli: bool = True

    @property
    def package(self) -> str:
        return f"laserline.sources.{self.name}"


SOURCES: tuple[Source, ...] = (
    Source("nyu", "nyu-labeled", "nyu", simulated_laser=True),
    Source("nyu_raw", "nyu-raw", "nyu", simulated_laser=True, cli=False),
    Source("kitti", "kitti-raw", "kitti", simulated_laser=False),
    Source("bag", "ros-bag", "nyu", simulated_laser=False),
)


def source(name: str) -> Source:
    """The source named ``name`` (its folder's name); ValueError for another name."""
    for s in SOURCES:
        if s.name == name:
            return s
    raise ValueError(f"no source {name!r}; the sources are {', '.join(s.name for s in SOURCES)}")


def by_dataset(dataset: str | None) -> Source:
    """The source whose records say ``dataset`` in their manifest; LaserlineError for another."""
    for s in SOURCES:
        if s.dataset == dataset:
            return s
    raise LaserlineError(
        f"records of dataset {dataset!r}: not one laserline prepares ({', '.join(s.dataset for s in SOURCES)})"
    )


def cli_modules() -> list[str]:
    """The modules whose ``COMMANDS`` the command line registers, in the table's order."""
    return [f"{s.package}.cli" for s in SOURCES if s.cli]

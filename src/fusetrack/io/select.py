"""Pick a reader from the path (as kiss-icp's ``guess_dataloader``).

============================================== ===============================================
path                                           reader
============================================== ===============================================
``*.bag``                                      ROS 1 bag: :class:`~fusetrack.io.rosbag.RosbagReader`
folder with ``metadata.yaml``, ``*.db3``,      ROS 2 bag (sqlite3 or MCAP; also the folders
``*.mcap``                                     :class:`~fusetrack.io.writer.BagWriter` writes)
``*.clf``, ``*.log``, ``*.clf.gz``,            CARMEN log: :class:`~fusetrack.io.carmen.CarmenReader`
``*.log.gz``
``*.zip`` holding exactly one ``*.bag``        the bag, unzipped into a temporary folder that is
                                               deleted when the reader is closed
============================================== ===============================================
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
import zipfile
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from fusetrack.errors import input_error
from fusetrack.io.base import Reader, TopicInfo
from fusetrack.messages import Message

CARMEN_SUFFIXES = (".clf", ".log", ".clf.gz", ".log.gz")
ROS2_SUFFIXES = (".db3", ".mcap")


def open_reader(path: str | Path, **kwargs: Any) -> Reader:
    """Open ``path`` with the reader its name calls for; ``kwargs`` go to that reader.

    A ``.zip`` holding one ``.bag`` is extracted to a temporary folder (it needs the bag's size
    in free space there); the folder is removed by the reader's :meth:`~Reader.close`.
    Raises :class:`~fusetrack.errors.InputError` naming ``path`` when it is missing or of no
    known kind.
    """
    p = Path(path)
    if not p.exists():
        raise input_error(p, "no such file or folder")
    name = p.name.lower()
    if p.is_dir():
        if (p / "metadata.yaml").is_file():
            from fusetrack.io.rosbag import RosbagReader

            return RosbagReader(p, **kwargs)
        raise input_error(p, "a folder without metadata.yaml is not a ROS 2 bag")
    if name.endswith(".bag") or name.endswith(ROS2_SUFFIXES):
        from fusetrack.io.rosbag import RosbagReader

        return RosbagReader(p, **kwargs)
    if name.endswith(CARMEN_SUFFIXES):
        from fusetrack.io.carmen import CarmenReader

        return CarmenReader(p, **kwargs)
    if name.endswith(".zip"):
        return _open_zipped_bag(p, **kwargs)
    raise input_error(
        p, "unknown log format (expected .bag, a ROS 2 bag folder, .db3, .mcap, .clf, .log, .clf.gz, .log.gz or .zip)"
    )


def _open_zipped_bag(path: Path, **kwargs: Any) -> Reader:
    from fusetrack.io.rosbag import RosbagReader

    try:
        with zipfile.ZipFile(path) as archive:
            bags = [i for i in archive.infolist() if i.filename.lower().endswith(".bag") and not i.is_dir()]
            if len(bags) != 1:
                raise input_error(path, f"a .zip must hold exactly one .bag, it holds {len(bags)}")
            tmp = Path(tempfile.mkdtemp(prefix="fusetrack-bag-"))
            try:
                target = tmp / Path(bags[0].filename).name
                with archive.open(bags[0]) as src, target.open("wb") as dst:
                    shutil.copyfileobj(src, dst, length=1 << 20)
            except BaseException:
                shutil.rmtree(tmp, ignore_errors=True)
                raise
    except (zipfile.BadZipFile, OSError, EOFError) as err:
        raise input_error(path, f"cannot unzip: {err}") from err
    try:
        kwargs.setdefault("source", f"{path} ({target.name})")
        return _TempDirReader(RosbagReader(target, **kwargs), tmp)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


class _TempDirReader(Reader):
    """A reader that deletes the folder it was unpacked into when closed."""

    def __init__(self, inner: Reader, tmpdir: Path) -> None:
        self._inner = inner
        self._tmpdir = tmpdir
        self.source = inner.source
        # A SIGTERM/Ctrl-C that lands after this reader is made but before the caller's ``with`` takes it would
        # leave the unzipped bag behind: the folder also goes when the reader is collected or the process exits.
        self._remove_tmpdir = weakref.finalize(self, shutil.rmtree, str(tmpdir), True)

    def topics(self) -> dict[str, TopicInfo]:
        return self._inner.topics()

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[Message]:
        return self._inner.messages(topics)

    def close(self) -> None:
        try:
            self._inner.close()
        finally:
            self._remove_tmpdir()

    def __getattr__(self, name: str) -> Any:
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._inner, name)

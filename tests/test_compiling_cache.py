"""numba's cache writes under a lock (ocm.compiling): processes that compile at once keep every entry."""

import fcntl

from numba.core import caching

from ocm import compiling


def _cache(tmp_path):
    compiling.compile_all()  # numba loaded: its cache writer is the locked one from then on
    return caching.IndexDataCacheFile(str(tmp_path), "kernel-1.py311", ("stamp", 1))


def test_a_save_holds_the_index_lock_and_releases_it(tmp_path):
    seen = []

    def probe(self, key, data):  # numba's save, as seen from another open file: the lock is taken
        with open(self._index_path + ".lock", "a") as g:
            try:
                fcntl.flock(g.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
                seen.append("free")
                fcntl.flock(g.fileno(), fcntl.LOCK_UN)
            except BlockingIOError:
                seen.append("held")

    cache = _cache(tmp_path)
    assert getattr(caching.IndexDataCacheFile.save, "original", None) is not None
    compiling._locked_save(probe)(cache, "sig-a", b"code")
    assert seen == ["held"]
    probe(cache, None, None)  # after the save: released
    assert seen == ["held", "free"]


def test_locked_saves_keep_every_entry_and_its_own_data(tmp_path):
    a, b = _cache(tmp_path), _cache(tmp_path)  # two writers of one index (two processes' view)
    a.save("sig-a", ("code", "a"))
    b.save("sig-b", ("code", "b"))
    a.save("sig-a", ("code", "a2"))  # a key saved again overwrites its own file only
    fresh = _cache(tmp_path)
    assert fresh.load("sig-a") == ("code", "a2") and fresh.load("sig-b") == ("code", "b")
    assert sorted(p.name for p in tmp_path.glob("*.nbc")) == ["kernel-1.py311.1.nbc", "kernel-1.py311.2.nbc"]

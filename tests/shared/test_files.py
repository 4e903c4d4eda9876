"""Atomic writes: two writers of one file (the ingest's housekeeping and the mission flushing
the same transforms.json) once shared a temporary, and one's rename found it gone."""

import threading

from flynerf.shared.files import atomic_write


def test_writers_of_one_file_in_several_threads_never_collide(tmp_path):
    path = tmp_path / "transforms.json"
    errors, bodies = [], [bytes([65 + i]) * 20_000 for i in range(4)]

    def write(body):
        try:
            for _ in range(200):
                atomic_write(path, body, fsync=False)
        except Exception as e:  # noqa: BLE001 - any failure is the finding
            errors.append(e)

    threads = [threading.Thread(target=write, args=(b,)) for b in bodies]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert errors == []
    assert path.read_bytes() in bodies  # one writer's whole content
    assert [p.name for p in tmp_path.iterdir()] == ["transforms.json"]  # no temporary left behind

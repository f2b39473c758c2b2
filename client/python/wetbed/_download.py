"""Result files written as the C++ client writes them: streamed to a
temporary file of this process, checked against size and SHA-256, fsynced,
renamed into place and the folder fsynced, so that a file is either absent,
the old one or the whole new one. An existing file with other content is
kept unless overwrite is asked for."""
import errno
import hashlib
import os

from ._errors import ChecksumError

CHUNK_BYTES = 1 << 20


def result_path(folder, job_name):
    """sweeps/1/jobs/0 -> FOLDER/sweeps-1-jobs-0.h5"""
    return os.path.join(folder, job_name.replace("/", "-") + ".h5")


def file_sha256(path):
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(CHUNK_BYTES), b""):
            h.update(block)
    return h.hexdigest()


def existing_sha256(path):
    """The SHA-256 of the file already at path; None when there is none."""
    if not os.path.lexists(path):
        return None
    if not os.path.isfile(path):
        raise FileExistsError(errno.EEXIST, "exists and is not a regular file; not replaced", path)
    return file_sha256(path)


def refuse_replacing(path):
    raise FileExistsError(
        errno.EEXIST, "exists with other content; not replaced (pass overwrite=True to replace it)", path)


def sync_folder(folder):
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def receive(chunks, tmp):
    """Writes the streamed chunks to tmp (created, must not exist); returns
    (bytes received, their SHA-256, the size and SHA-256 the server
    announced in its first message)."""
    h = hashlib.sha256()
    received = 0
    total, announced = -1, ""
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o666)
    with os.fdopen(fd, "wb") as f:
        for chunk in chunks:
            if total < 0:
                total, announced = chunk.total_size_bytes, chunk.sha256
            f.write(chunk.data)
            h.update(chunk.data)
            received += len(chunk.data)
        f.flush()
        os.fsync(f.fileno())
    return received, h.hexdigest(), total, announced


def download_job(job, folder, overwrite, open_stream):
    """Downloads one SUCCEEDED job's result into folder; returns what was
    done as a dict (job, state, path, status written | unchanged, bytes,
    sha256). open_stream(name) gives the DownloadResult chunks."""
    path = result_path(folder, job.name)
    recorded = job.result.file_sha256
    old = existing_sha256(path)
    entry = {"job": job.name, "state": "SUCCEEDED", "path": path}
    if old is not None and recorded:
        if old == recorded:
            return {**entry, "status": "unchanged", "bytes": os.path.getsize(path), "sha256": old}
        if not overwrite:
            refuse_replacing(path)
    tmp = f"{path}.part.{os.getpid()}"
    if os.path.lexists(tmp):
        os.unlink(tmp)  # a leftover of a killed process that had our pid
    try:
        received, sha, total, announced = receive(open_stream(job.name), tmp)
        expected = recorded or announced
        if received != total or sha != announced or sha != expected:
            raise ChecksumError(
                f"{job.name}: the file does not match its checksum ({received} of {total} bytes, "
                f"sha256 {sha}, expected {expected}); nothing written")
        if old is not None and not recorded:
            if old == sha:
                os.unlink(tmp)
                return {**entry, "status": "unchanged", "bytes": received, "sha256": sha}
            if not overwrite:
                refuse_replacing(path)
        os.replace(tmp, path)
    except BaseException:
        if os.path.lexists(tmp):
            os.unlink(tmp)
        raise
    sync_folder(folder)
    return {**entry, "status": "written", "bytes": received, "sha256": sha}

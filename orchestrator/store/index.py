"""What a store holds as done, and the reads of it: the ids of completed evaluations and of
completed jobs of a registered kind, the files holding their rows, and those rows.

Completion is decided by what the store holds, never by a controller's memory: an
evaluation is done when its Parquet file exists under its id and hashes to its sidecar (on a
bucket: exists), or when its id is listed in the parts manifest under a part that checks out
against it (its digest; on a bucket its size: `orchestrator.store.parts`). An id found in
both counts once. A damaged file is never counted: a writable store moves it under
`damaged/`, so the next run recomputes it."""

from __future__ import annotations

import contextlib
import hashlib
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.fs as pafs
import pyarrow.parquet as pq

from intact.contract import RECORDS_DIR, ROWS_DIR, SHA256_SUFFIX
from intact.data.manifest import sha256_file, write_text_atomic
from orchestrator.store.artifacts import Artifacts
from orchestrator.store.parts import Parts
from orchestrator.store.records import conform
from orchestrator.store.verify import Checked


class Index(Parts, Artifacts):
    """The done sets of a store, each file checked by hash, and the rows they name."""

    def done_evals(self) -> set[str]:
        """The ids of every completed evaluation: a records file that hashes to its sidecar.
        A damaged one (truncated, edited) is never counted; in a writable store it is moved
        aside, so the evaluation runs again. A file written before sidecars existed counts
        when it reads in full (its sidecar is written then, in a writable store).

        Hashes already checked are remembered in `records/.verified` by the size and mtime
        of the file and of its sidecar (as git's index does): a file whose listing still
        matches is not hashed again, so a resume of 100k evaluations reads no records."""
        sel = pafs.FileSelector(self._p(RECORDS_DIR), allow_not_found=True)
        infos = {
            info.path.rsplit("/", 1)[-1]: info
            for info in self.fs.get_file_info(sel)
            if info.type == pafs.FileType.File
        }
        known = self._read_verified() if self.local else {}
        verified: Checked = {}
        done = set()
        for name, info in infos.items():
            if not name.endswith(".parquet") or name.startswith("."):
                continue
            eval_id = name[: -len(".parquet")]
            if self.local:
                side_info = infos.get(name + SHA256_SUFFIX)
                if side_info is not None:
                    key = (info.size, info.mtime_ns, side_info.size, side_info.mtime_ns)
                    entry = known.get(name)
                    if entry is not None and entry[:4] == key:
                        verified[name] = entry
                        done.add(eval_id)
                        continue
                path = Path(self.records_path(eval_id))
                side = path.with_name(name + SHA256_SUFFIX)
                if side_info is None and not self._adopt(path, side):
                    continue
                digest = self._verify(path, side)
                if not digest:
                    continue
                if side_info is not None:
                    verified[name] = (*key, digest)
            done.add(eval_id)
        done |= self._done_parts(known, verified)
        if self.local and self.writable and verified != known:
            self._write_verified(verified)
        return done

    def _adopt(self, path: Path, side: Path) -> bool:
        """A records file without a sidecar (written by an older version): counted if it
        reads in full; its sidecar is written so later checks are by hash."""
        try:
            pq.read_table(path)
        except FileNotFoundError:
            return False
        except Exception as exc:  # noqa: BLE001 - any unreadable file is damaged
            self._damage([path], f"{path.name} cannot be read: {type(exc).__name__}")
            return False
        digest = sha256_file(path)
        if not self.writable:
            st = path.stat()
            self._verified[str(path)] = (st.st_size, st.st_mtime_ns, digest)
            return True
        write_text_atomic(side, digest + "\n")
        return True

    def record_files(self, eval_ids: set[str] | None = None) -> tuple[list[str], bool]:
        """The files holding the records of `eval_ids` (default: every done evaluation):
        the parts that hold any of them and the per-job files of the others, each id in
        exactly one file. The flag says whether a part also holds other evaluations, so a
        reader must keep only the rows of `eval_ids`."""
        ids = self.done_evals() if eval_ids is None else set(eval_ids)
        files: list[str] = []
        folded: set[str] = set()
        mixed = False
        for part in self.verified_parts():
            held = ids.intersection(part.evals)
            if held:
                files.append(self.parts_path(part.path))
                folded |= held
                mixed = mixed or len(held) < len(part.evals)
        files += [self.records_path(i) for i in sorted(ids - folded)]
        return files, mixed

    def read_records(self, eval_ids: set[str] | None = None) -> pa.Table:
        """The rows of `eval_ids` (default: every done evaluation), each exactly once, in
        the declared schema (a file written before it is upgraded as it is read)."""
        ids = self.done_evals() if eval_ids is None else set(eval_ids)
        files, mixed = self.record_files(ids)
        tables = [conform(pq.read_table(f, filesystem=self.fs)) for f in files]
        if not tables:
            return pa.table({})
        table = pa.concat_tables(tables, promote_options="permissive")
        if mixed:
            table = table.filter(pc.is_in(table["job_id"], pa.array(sorted(ids), pa.string())))
        return table

    def done_rows(self, kind: str) -> set[str]:
        """The ids of the completed jobs of `kind`: a rows file whose bytes hash to its
        sidecar. A damaged one is never counted; in a writable store it is moved aside with
        its sidecar (deleted on object storage), so its job runs again."""
        sel = pafs.FileSelector(self._p(ROWS_DIR, kind), allow_not_found=True)
        names = {
            info.base_name for info in self.fs.get_file_info(sel)
            if info.type == pafs.FileType.File
        }  # fmt: skip
        done = set()
        for name in sorted(n for n in names if n.endswith(".parquet") and n[0] != "."):
            job_id = name[: -len(".parquet")]
            path = self.rows_path(kind, job_id)
            try:
                with self.fs.open_input_stream(path + SHA256_SUFFIX) as f:
                    want = f.read().decode().strip()
                with self.fs.open_input_stream(path) as f:
                    got = hashlib.sha256(f.read()).hexdigest()
            except (OSError, UnicodeDecodeError):
                want, got = "", "unreadable"
            if got == want:
                done.add(job_id)
                continue
            why = f"{kind} rows do not match their SHA-256"
            if self.local:
                self._damage([Path(path), Path(path + SHA256_SUFFIX)], why)
                continue
            self.damaged[path] = why
            if self.writable:  # no rename on object storage: the damaged copy goes
                for leftover in (path, path + SHA256_SUFFIX):
                    with contextlib.suppress(OSError):
                        self.fs.delete_file(leftover)
        return done

    def read_rows(self, kind: str, job_ids: set[str] | None = None) -> pa.Table:
        """The rows of `job_ids` (default: every done job) of `kind`, each file once."""
        ids = self.done_rows(kind) if job_ids is None else set(job_ids)
        tables = [pq.read_table(self.rows_path(kind, i), filesystem=self.fs) for i in sorted(ids)]
        return pa.concat_tables(tables, promote_options="permissive") if tables else pa.table({})

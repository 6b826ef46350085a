"""Run ``ppocma train ARGS...`` and SIGKILL the process in the middle of one write (for test_rundir.py).

    python tests/killwrite.py WHAT ITERATION -- train ARGS...

WHAT is ``checkpoint`` (half of checkpoint.pt's temporary file written), ``progress`` (half of the
iteration's row appended to progress.csv) or ``run.json`` (half of the new run.json's temporary
file written); ITERATION is the iteration whose write is cut (``run.json`` is cut at the first
update to hold a resume's entry, ITERATION is ignored).  The kill is the process's own SIGKILL, so
nothing of Python's cleanup runs, exactly as when the machine or the user kills it.
"""

import io
import os
import signal
import sys


def die() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def main() -> None:
    what, at = sys.argv[1], int(sys.argv[2])
    argv = sys.argv[sys.argv.index("--") + 1:]

    import torch

    import ppocma.runs.progress as tr

    if what == "checkpoint":
        save = torch.save

        def cut_save(obj, f, *args, **kwargs):
            if isinstance(obj, dict) and obj.get("meta", {}).get("iteration") == at:
                buf = io.BytesIO()
                save(obj, buf, *args, **kwargs)
                with open(f, "wb") as fh:
                    fh.write(buf.getvalue()[: buf.tell() // 2])
                    fh.flush()
                    os.fsync(fh.fileno())
                die()
            return save(obj, f, *args, **kwargs)

        torch.save = cut_save
    elif what == "progress":
        append = tr.ProgressLog.append

        def cut_append(self, row):
            if row["iteration"] == at:
                text = tr.format_row(row)
                with open(self.path, "a") as fh:
                    fh.write(text[: len(text) // 2])
                    fh.flush()
                    os.fsync(fh.fileno())
                die()
            return append(self, row)

        tr.ProgressLog.append = cut_append
    elif what == "run.json":
        import ppocma.runs.train as train_loop
        from ppocma.utils.fileio import atomic_path

        write = train_loop.atomic_write

        def cut_write(path, data):
            if path.name == "run.json" and b'"from_iteration"' in data:
                with atomic_path(path) as tmp:
                    tmp.write_bytes(data[: len(data) // 2])
                    die()
            return write(path, data)

        train_loop.atomic_write = cut_write
    else:
        raise SystemExit(f"unknown write {what!r}")

    from ppocma.cli import main as cli

    raise SystemExit(cli(argv))


if __name__ == "__main__":
    main()

"""Process helpers for tests that check what a signal leaves behind (Linux /proc)."""

from pathlib import Path


def alive(pid: int) -> bool:
    """True while ``pid`` runs: it exists and is not a zombie (state Z, not yet reaped)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"

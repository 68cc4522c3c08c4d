"""cube3.process.keep_freed_memory: freed message-sized blocks are reused, not faulted in again.

Run in fresh interpreters (the setting is process-wide and must come before threads start)."""
import subprocess
import sys
import textwrap

import pytest

PROBE = textwrap.dedent("""
    import resource, sys, threading
    if sys.argv[1] == "tuned":
        from cube3.process import keep_freed_memory
        assert keep_freed_memory() is True
        assert keep_freed_memory() is True  # idempotent
    def churn(n=60, size=4 << 20):
        for i in range(n):
            b = bytes(size)          # a 4 MiB message, as gRPC hands over
            b2 = b"".join((b"x", b))  # and the copy a deserializer or serializer makes
            del b, b2
    churn(4)
    t = threading.Thread(target=churn)  # thread arenas too (gRPC's threads allocate)
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    churn()
    t.start(); t.join()
    print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0)
""")


def faults(mode: str) -> int:
    out = subprocess.run([sys.executable, "-c", PROBE, mode], capture_output=True, text=True, check=True)
    return int(out.stdout.split()[-1])


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc mallopt")
def test_freed_blocks_are_reused_without_page_faults():
    pages = 2 * 60 * 2 * (4 << 20) // 4096  # every block of both loops faulted in afresh
    plain, tuned = faults("plain"), faults("tuned")
    assert plain > pages // 4  # the default: most blocks come fresh from the kernel
    assert tuned < pages // 20, (plain, tuned)

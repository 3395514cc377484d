"""Child process of :func:`railcosim.fmus.build.build_fmus`: runs pythonfmu's builder.

pythonfmu imports each FMU script while building; doing that in a child process keeps the
caller's interpreter free of the FMUs' modules.
"""

from __future__ import annotations

import json
import sys


def main(argv: list[str]) -> int:
    """Build every job of the JSON list in ``argv[1]`` (keys ``script``, ``dest``, ``package``)."""
    from pythonfmu.builder import FmuBuilder

    for job in json.loads(argv[1]):
        path = FmuBuilder.build_FMU(job["script"], dest=job["dest"], project_files=[job["package"]])
        print(f"built {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv))

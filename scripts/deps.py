"""Print the project's runtime and test dependencies from pyproject.toml (for the Makefile)."""
import pathlib

import tomllib

meta = tomllib.loads((pathlib.Path(__file__).resolve().parents[1] / "pyproject.toml").read_text())["project"]
deps = list(meta["dependencies"])
for extra in meta.get("optional-dependencies", {}).values():
    deps += extra
print(" ".join(d.replace(" ", "") for d in deps))

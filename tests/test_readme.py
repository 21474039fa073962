"""README's "Development" layout names the modules and packages recepfl/ has, and no others."""

import re

from conftest import ROOT


def _layout_block() -> str:
    text = (ROOT / "README.md").read_text()
    start = text.index("- The layout of `recepfl/`")
    return text[text.index("```", start) + 3:text.index("```", text.index("```", start) + 3)]


def test_readme_layout_is_the_package_layout():
    block = _layout_block()
    words = set(re.findall(r"[a-z_0-9]+", block))
    package = ROOT / "recepfl"
    missing = []
    for path in sorted(package.rglob("*.py")):
        if "__pycache__" in path.parts or path.name in ("__init__.py", "__main__.py"):
            continue
        relative = path.relative_to(package)
        if relative.parent.name == "cli":
            continue                    # one module per command: named by the command table, not here
        if path.stem not in words:
            missing.append(str(relative))
    for sub in sorted(p for p in package.iterdir() if (p / "__init__.py").is_file()):
        if f"{sub.name}/" not in block:
            missing.append(f"{sub.name}/")
    assert not missing, f"README's layout leaves out {missing}"
    named = {m.rstrip("/") for m in re.findall(r"^  ([a-z_0-9/]+)", block, flags=re.M)} - {"__init__.py"}
    for name in named:
        assert (package / name).is_dir() or (package / f"{name}.py").is_file(), f"README names {name}, which is gone"

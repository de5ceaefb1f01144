"""Print the N-th shell command of the README's "Quick start" section (1: predict, 2: tests).

CI runs exactly what the README says: `bash -c "$(python3 .ci/readme_command.py 1)"`.
"""
import re
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def quick_start_commands() -> list[str]:
    text = README.read_text(encoding="utf-8")
    section = re.search(r"^## Quick start\n(.*?)(?=^## )", text, re.M | re.S)
    if section is None:
        sys.exit(f"{README}: no '## Quick start' section")
    blocks = re.findall(r"^```bash\n(.*?)^```", section.group(1), re.M | re.S)
    return [b.strip() for b in blocks]


if __name__ == "__main__":
    n = int(sys.argv[1])
    commands = quick_start_commands()
    if not 1 <= n <= len(commands):
        sys.exit(f"{README}: the Quick start section has {len(commands)} bash blocks, not {n}")
    print(commands[n - 1])

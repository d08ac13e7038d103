"""Check that every relative link in README.md and docs/ resolves (file and #anchor).

Run from anywhere: python3 docs/check_links.py  (exit status 1 on a broken link).
Also refuses absolute paths of a machine (under the work, root, tmp or home folders) in the pages.
"""
import re
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").rglob("*.md"))]
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")
ABSOLUTE = re.compile(r"(?<![\w.])/(work|root|tmp|home)/")


def strip_code(text: str) -> str:
    text = re.sub(r"```.*?```", "", text, flags=re.S)
    return re.sub(r"`[^`\n]*`", "", text)


def anchors(path: Path) -> set[str]:
    seen: dict[str, int] = {}
    out = set()
    text = re.sub(r"```.*?```", "", path.read_text(), flags=re.S)
    for line in text.splitlines():
        m = re.match(r"#{1,6}\s+(.*)", line)
        if not m:
            continue
        slug = re.sub(r"[^\w\- ]", "", m.group(1).replace("`", "").strip().lower()).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    out.update(re.findall(r'<a id="([^"]+)"', text))
    return out


def main() -> int:
    bad = []
    count = 0
    for page in PAGES:
        text = page.read_text()
        for m in ABSOLUTE.finditer(text):
            bad.append(f"{page.relative_to(ROOT)}: absolute path {text[m.start():m.start() + 30]!r}")
        for target in LINK.findall(strip_code(text)):
            if re.match(r"[a-z]+:", target):  # http:, https:, mailto:
                continue
            count += 1
            file, _, anchor = target.partition("#")
            dest = (page.parent / file).resolve() if file else page
            if not dest.exists():
                bad.append(f"{page.relative_to(ROOT)}: {target}: no such file")
            elif anchor and dest.suffix == ".md" and anchor not in anchors(dest):
                bad.append(f"{page.relative_to(ROOT)}: {target}: no such anchor")
    print(f"{len(PAGES)} pages, {count} relative links, {len(bad)} problems")
    for b in bad:
        print("  " + b)
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())

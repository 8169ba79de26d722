"""The project's prose, read once: the README (the front page) and the pages of doc/."""

import pathlib

REPO = pathlib.Path(__file__).resolve().parents[1]
README = (REPO / 'README.md').read_text()
PAGES = {path.stem: path.read_text() for path in sorted((REPO / 'doc').glob('*.md'))}
#: Everything a claim may stand in: the front page, then every reference page.
DOCS = '\n'.join([README, *PAGES.values()])

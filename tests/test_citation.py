"""CITATION.cff is valid Citation File Format 1.2.0 and names the package's version.

The schema (tests/data/citation-file-format-1.2.0.schema.json) is the Citation File
Format's own (citation-file-format/citation-file-format, CC-BY-4.0), as cffconvert 2.0.0
ships it."""

import json
import os

import pytest

import undulating_marl

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _cff():
    yaml = pytest.importorskip("yaml")
    with open(os.path.join(ROOT, "CITATION.cff")) as f:
        return yaml.safe_load(f)


def test_citation_file_is_valid_against_the_schema():
    jsonschema = pytest.importorskip("jsonschema")
    with open(os.path.join(ROOT, "tests", "data", "citation-file-format-1.2.0.schema.json")) as f:
        schema = json.load(f)
    data = _cff()
    data["date-released"] = str(data["date-released"])  # YAML may read it as a date
    jsonschema.validate(data, schema)
    broken = {k: v for k, v in data.items() if k != "authors"}
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(broken, schema)


def test_citation_names_this_version_and_the_source_paper():
    data = _cff()
    assert data["version"] == undulating_marl.__version__
    assert any(r["title"] == "Optimized Formation Control in Undulating Fields" for r in data["references"])


def test_the_docs_bibtex_names_this_version():
    import re

    with open(os.path.join(ROOT, "docs", "index.md")) as f:
        block = re.search(r"```bibtex\n(.*?)```", f.read(), re.S)
    assert block and f"version = {{{undulating_marl.__version__}}}" in block.group(1)

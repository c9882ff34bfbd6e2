"""Summarise a pytest JUnit XML file: the counts, the skipped tests by reason, the failures.

    python3 scripts/junit_summary.py RESULTS.xml

Used by ``scripts/device_check.sh`` for its ``summary.md``, so that what a
machine skipped is listed test by test, under the reason pytest gave
(``pytest --junitxml``; pytest's own ``-rs`` folds skips by file and line).
Prints Markdown:

* one line of counts: passed (an unexpected pass of an ``xfail`` test among
  them: JUnit XML does not tell it apart), failed, errors, skipped, xfailed, and the
  modules skipped whole (``pytest.skip(..., allow_module_level=True)``, e.g. a
  module whose optional dependency is missing: their tests are never collected,
  so they are named as modules);
* ``skipped, by reason``: each reason, how many, and the tests
  (``module::test``, pytest's ``classname`` with the test's name);
* ``failed`` / ``errors``: each test with the first line of its message.

Exit status 0, or 1 with a one-line error for a file that is missing or is not
pytest's JUnit XML. Standard library only: the machine it runs on may have
nothing else.
"""

from __future__ import annotations

import ast
import sys
import xml.etree.ElementTree as ET
from collections import defaultdict
from pathlib import Path


def _module_skip_reason(text: str) -> str | None:
    """The reason of a module skipped at collection: pytest writes the skip's
    ``(path, line, "Skipped: reason")`` as the element's text."""
    try:
        _, _, reason = ast.literal_eval(text.strip())
    except (ValueError, SyntaxError, TypeError):
        return None
    return str(reason).removeprefix("Skipped: ")


def summarise(xml_path: Path) -> dict:
    """The outcomes of ``xml_path``: ``counts`` (name -> n), ``skipped``
    (reason -> test ids), ``failed`` and ``errors`` ((test id, message) lists).
    A test id is ``module::test`` (pytest's dotted ``classname``, then the name);
    a module skipped whole is its dotted name."""
    try:
        tree = ET.parse(xml_path)
    except ET.ParseError as exc:
        raise ValueError(f"{xml_path}: not XML ({exc})") from None
    top = tree.getroot()
    suites = [top] if top.tag == "testsuite" else top.findall("testsuite")
    if top.tag not in ("testsuite", "testsuites") or not suites:
        raise ValueError(f"{xml_path}: not a JUnit XML file (root <{top.tag}>)")
    counts = dict.fromkeys(("passed", "failed", "errors", "skipped", "xfailed",
                            "modules skipped"), 0)
    skipped, failed, errors = defaultdict(list), [], []
    for case in (c for s in suites for c in s.iter("testcase")):
        name = f"{case.get('classname')}::{case.get('name')}" if case.get("classname") \
            else case.get("name", "?")
        skip, fail, err = case.find("skipped"), case.find("failure"), case.find("error")
        if skip is not None and skip.get("type") == "pytest.xfail":
            counts["xfailed"] += 1
        elif skip is not None:
            whole = _module_skip_reason(skip.text or "") if skip.get("message") == \
                "collection skipped" else None
            if whole is not None:
                counts["modules skipped"] += 1
                skipped[whole].append(f"{name} (whole module)")
            else:
                counts["skipped"] += 1
                skipped[skip.get("message", "")].append(name)
        elif fail is not None:
            counts["failed"] += 1
            failed.append((name, (fail.get("message") or "").splitlines()[:1]))
        elif err is not None:
            counts["errors"] += 1
            errors.append((name, (err.get("message") or "").splitlines()[:1]))
        else:
            counts["passed"] += 1
    return {"counts": counts, "skipped": dict(skipped), "failed": failed, "errors": errors}


def markdown(summary: dict) -> str:
    counts = summary["counts"]
    line = ", ".join(f"{n} {k}" for k, n in counts.items()
                     if k != "modules skipped" and (n or k in ("passed", "failed", "errors",
                                                              "skipped")))
    if counts["modules skipped"]:
        line += f"; {counts['modules skipped']} module(s) skipped whole"
    lines = [line]
    if summary["skipped"]:
        lines += ["", "skipped, by reason:"]
        for reason, tests in sorted(summary["skipped"].items(), key=lambda kv: -len(kv[1])):
            lines.append(f"- {reason} ({len(tests)}): " + ", ".join(tests))
    for title in ("failed", "errors"):
        if summary[title]:
            lines += ["", f"{title}:"]
            lines += [f"- {name}" + (f": {msg[0]}" if msg else "")
                      for name, msg in summary[title]]
    return "\n".join(lines) + "\n"


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1 or argv[0] in ("-h", "--help"):
        print(__doc__.split("\n\n")[1].strip(), file=sys.stderr)
        return 0 if argv and argv[0] in ("-h", "--help") else 2
    try:
        print(markdown(summarise(Path(argv[0]))), end="")
    except (OSError, ValueError) as exc:
        print(f"junit_summary: error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The documentation holds together: every relative link and image in README.md, the
package READMEs and docs/*.md resolves to a file (and an #anchor to a heading of it,
as GitHub makes anchors); no tracked file points a reader at documents this
repository does not have; no README.md grows to 15 KB or more; every package has a
README.md with the sections a ROS user looks for (Executables, Topics, Parameters);
every test docs/safety.md names as keeping a promise exists.

Plain pytest and the standard library: no ROS, no build needed. Each checker is a
function of file contents, tried first on small broken examples (so that each check
is seen failing), then on the repository.
"""

from __future__ import annotations

import os
import re
import subprocess
import unicodedata
from pathlib import Path
from urllib.parse import unquote

import pytest

ROOT = Path(__file__).resolve().parent.parent
THIS = Path(__file__).resolve()

#: A README.md must stay under this many bytes (15 KB).
README_LIMIT = 15_000
#: Headings every package README has (a package with no such item says so under it).
PACKAGE_SECTIONS = ("Executables", "Topics", "Parameters")
#: A Markdown file named in text (docs/conventions.md: every document the project names
#: is one of its own).
MD_NAME = re.compile(r"(?<![\w/.-])([\w.-]+\.md)\b")
#: A relative path climbing out of its directory ("../x/y").
CLIMB = re.compile(r"(?<![\w.])(\.\./[\w./-]*[\w-])")
#: Files searched for mentions of documents the repository does not have.
SEARCHED_SUFFIXES = (".md", ".py", ".yaml", ".xml", ".cfg")
#: Directories never searched when git cannot list the files.
UNTRACKED_DIRS = {".git", ".venv", "build", "install", "log", "runs", "__pycache__",
                  ".pytest_cache", ".hypothesis"}

FENCE = re.compile(r"^ {0,3}(`{3,}|~{3,})")
ATX = re.compile(r"^ {0,3}(#{1,6})(?:[ \t]+(.*?))?[ \t]*$")
#: Inline link or image: [text](target "title") / ![alt](target).
INLINE_LINK = re.compile(r"(!?)\[((?:[^\[\]]|\[[^\]]*\])*)\]"
                         r"\(\s*(<[^>]*>|[^\s)]*)(?:\s+[\"'(][^)]*)?\s*\)")
#: Reference definition: [id]: target
REFERENCE_DEF = re.compile(r"^ {0,3}\[[^\]]+\]:\s*(<[^>]*>|\S+)")
CODE_SPAN = re.compile(r"(`+)(.+?)\1")
SCHEME = re.compile(r"^[a-zA-Z][a-zA-Z0-9+.-]*:")


# -- reading Markdown ------------------------------------------------------------------

def prose_lines(text: str) -> list[tuple[int, str]]:
    """(line number, line) of the lines outside fenced code blocks."""
    out, fence = [], None
    for number, line in enumerate(text.splitlines(), 1):
        m = FENCE.match(line)
        if fence is None:
            if m:
                fence = m.group(1)
                continue
            out.append((number, line))
        elif m and m.group(1)[0] == fence[0] and len(m.group(1)) >= len(fence) \
                and not line.strip()[len(m.group(1)):].strip():
            fence = None
    return out


def heading_texts(text: str) -> list[tuple[int, int, str]]:
    """(line, level, text) of each ATX heading outside code blocks."""
    out = []
    for number, line in prose_lines(text):
        m = ATX.match(line)
        if m:
            content = re.sub(r"[ \t]+#+$", "", m.group(2) or "").strip()
            out.append((number, len(m.group(1)), content))
    return out


def rendered(heading: str) -> str:
    """The text GitHub renders for a heading's Markdown: code spans without their
    backticks, links as their text, images and HTML tags dropped, emphasis marks off."""
    s = re.sub(r"!\[[^\]]*\]\([^)]*\)", "", heading)
    s = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", s)
    s = re.sub(r"<[^>]+>", "", s)
    s = CODE_SPAN.sub(lambda m: m.group(2), s)
    s = s.replace("*", "")
    s = re.sub(r"(?<!\w)_+|_+(?!\w)", "", s)  # _emphasis_, not snake_case
    return s.strip()


def slug(heading: str) -> str:
    """GitHub's anchor of a heading (github-slugger): the rendered text lower-cased,
    every character that is not a letter, digit, mark, '_', '-' or space removed,
    each space turned into '-'."""
    keep = []
    for ch in rendered(heading).lower():
        cat = unicodedata.category(ch)
        if ch in " -_" or cat[0] in "LNM":
            keep.append("-" if ch == " " else ch)
    return "".join(keep)


def anchors(text: str) -> set[str]:
    """Every anchor a file offers: its headings' slugs, repeats numbered -1, -2, ...
    as GitHub numbers them."""
    seen: dict[str, int] = {}
    out = set()
    for _, _, heading in heading_texts(text):
        base = slug(heading)
        n = seen.get(base, 0)
        seen[base] = n + 1
        out.add(base if n == 0 else f"{base}-{n}")
    return out


def links(text: str) -> list[tuple[int, str, bool]]:
    """(line, target, is_image) of every inline link, image and reference definition
    outside code blocks and code spans."""
    out = []
    for number, line in prose_lines(text):
        m = REFERENCE_DEF.match(line)
        if m:
            out.append((number, m.group(1).strip("<>"), False))
            continue
        bare = CODE_SPAN.sub(lambda m: " " * len(m.group(0)), line)
        for m in INLINE_LINK.finditer(bare):
            out.append((number, m.group(3).strip("<>"), m.group(1) == "!"))
    return out


def link_problems(md_file: Path, root: Path, read=lambda p: p.read_text(encoding="utf-8")
                  ) -> list[str]:
    """What is wrong with md_file's relative links: a target that is not a file of the
    repository, or an #anchor that no heading of the target makes."""
    text = read(md_file)
    problems = []
    where = md_file.relative_to(root)
    for number, target, is_image in links(text):
        if not target or SCHEME.match(target) or target.startswith("//"):
            continue  # an absolute URL (https:, mailto:): not ours to check
        what = "image" if is_image else "link"
        path_part, _, anchor = target.partition("#")
        path_part = unquote(path_part)
        if path_part:
            dest = (md_file.parent / path_part).resolve()
            try:
                dest.relative_to(root)
            except ValueError:
                problems.append(f"{where}:{number}: {what} {target!r} leaves the repository")
                continue
            if not dest.is_file():
                kind = "a directory, not a file" if dest.is_dir() else "no such file"
                problems.append(f"{where}:{number}: {what} {target!r}: {kind}")
                continue
        else:
            dest = md_file
        if anchor and dest.suffix.lower() == ".md":
            if unquote(anchor).lower() not in anchors(read(dest)):
                problems.append(f"{where}:{number}: {what} {target!r}: no heading of "
                                f"{dest.relative_to(root)} has the anchor #{anchor}")
    return problems


def sections(text: str) -> dict[str, str]:
    """Heading text (rendered, lower-cased) -> the text under it, up to the next
    heading of the same or a higher level (subsections included)."""
    lines = text.splitlines()
    heads = heading_texts(text)
    out = {}
    for i, (number, level, heading) in enumerate(heads):
        end = len(lines) + 1
        for later_number, later_level, _ in heads[i + 1:]:
            if later_level <= level:
                end = later_number
                break
        body = "\n".join(lines[number:end - 1])
        out.setdefault(rendered(heading).lower(), body)
    return out


def package_readme_problems(package: Path, root: Path) -> list[str]:
    """A package without README.md, or whose README lacks (or leaves empty) one of
    the sections Executables, Topics, Parameters."""
    readme = package / "README.md"
    name = package.relative_to(root)
    if not readme.is_file():
        return [f"{name}: package without README.md"]
    found = sections(readme.read_text(encoding="utf-8"))
    problems = []
    for section in PACKAGE_SECTIONS:
        body = found.get(section.lower())
        if body is None:
            problems.append(f"{name}/README.md: no heading {section!r} (a package with "
                            f"none says so under it, e.g. 'None.')")
        elif not body.strip():
            problems.append(f"{name}/README.md: heading {section!r} with nothing under it "
                            "(write 'None.' if the package has none)")
    return problems


def foreign_mentions(files: list[Path], root: Path) -> list[str]:
    """file:line: text of each mention of a document the repository does not have: a
    Markdown file named that is none of root's, or a relative path that leads out of
    root."""
    own = {f.name for f in root.rglob("*.md")} if files else set()
    out = []
    for path in files:
        if path.is_symlink():
            continue  # its target is searched in its own right
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        for number, line in enumerate(text.splitlines(), 1):
            named = any(m not in own for m in MD_NAME.findall(line))
            climbs = any(not (path.parent / c).resolve().is_relative_to(root.resolve())
                         for c in CLIMB.findall(line))
            if named or climbs:
                out.append(f"{path.relative_to(root)}:{number}: {line.strip()}")
    return out


def size_problems(readmes: list[Path], root: Path, limit: int = README_LIMIT) -> list[str]:
    return [f"{p.relative_to(root)}: {p.stat().st_size} bytes, must stay under {limit}"
            for p in readmes if p.stat().st_size >= limit]


# -- the repository's files ----------------------------------------------------------

def tracked_files(root: Path) -> list[Path]:
    """The repository's files (git ls-files; a walk when git cannot list them)."""
    try:
        out = subprocess.run(["git", "ls-files", "-z"], cwd=root, capture_output=True,
                             check=True, timeout=30).stdout.decode()
        names = [n for n in out.split("\0") if n]
    except (OSError, subprocess.SubprocessError):
        names = []
        for dirpath, dirnames, filenames in os.walk(root):
            dirnames[:] = [d for d in dirnames if d not in UNTRACKED_DIRS]
            names += [os.path.relpath(os.path.join(dirpath, f), root) for f in filenames]
    return [root / n for n in names]


def packages(root: Path) -> list[Path]:
    """Top-level directories holding a package.xml."""
    return sorted(p for p in root.iterdir() if (p / "package.xml").is_file())


def documentation(root: Path) -> list[Path]:
    """README.md, every top-level directory's README.md, docs/*.md."""
    files = [root / "README.md"]
    files += sorted(p for p in root.glob("*/README.md") if p.parent.name not in UNTRACKED_DIRS)
    files += sorted((root / "docs").glob("*.md"))
    return [f for f in files if f.is_file()]


# -- the checkers can fail ----------------------------------------------------------

def test_slugs_are_githubs():
    assert slug("The node graph") == "the-node-graph"
    assert slug("`heli up`: start a scenario") == "heli-up-start-a-scenario"
    assert slug("Realtime vs lockstep (sim time)") == "realtime-vs-lockstep-sim-time"
    assert slug("heli_plant: the rig") == "heli_plant-the-rig"
    assert slug("K_f from the hover voltage") == "k_f-from-the-hover-voltage"
    assert slug("Noise, λ and ė") == "noise-λ-and-ė"
    assert anchors("# A\n## A\n```\n# not a heading\n```\n## A\n") == {"a", "a-1", "a-2"}


def test_a_broken_link_image_or_anchor_is_found(tmp_path):
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "model.md").write_text("# Model\n\n## The rig\n", encoding="utf-8")
    (tmp_path / "docs" / "images").mkdir()
    readme = tmp_path / "README.md"
    readme.write_text(
        "# heli\n\n## Start here\n\n"
        "[fine](docs/model.md#the-rig) [fine too](#start-here) [web](https://ros.org)\n"
        "[gone](docs/control.md) ![gone](docs/images/none.png)\n"
        "[bad anchor](docs/model.md#the-rigs) [bad local](#nowhere)\n"
        "[a directory](docs/images) [outside](../elsewhere.md)\n"
        "`[in code](docs/nothing.md)`\n\n```\n[in a block](docs/nothing.md)\n```\n",
        encoding="utf-8")
    problems = link_problems(readme, tmp_path)
    assert len(problems) == 6, problems
    for expected in ("docs/control.md", "none.png", "#the-rigs", "#nowhere",
                     "a directory", "leaves the repository"):
        assert any(expected in p for p in problems), (expected, problems)


def test_a_package_readme_without_its_sections_is_found(tmp_path):
    pkg = tmp_path / "heli_x"
    pkg.mkdir()
    (pkg / "package.xml").write_text("<package/>", encoding="utf-8")
    assert package_readme_problems(pkg, tmp_path) == ["heli_x: package without README.md"]
    (pkg / "README.md").write_text(
        "# heli_x\n\n## Executables\n\nNone.\n\n## Topics\n\n## Parameters\n\n"
        "### x\n\n| a | b |\n", encoding="utf-8")
    problems = package_readme_problems(pkg, tmp_path)
    assert len(problems) == 1 and "'Topics' with nothing under it" in problems[0], problems
    (pkg / "README.md").write_text("# heli_x\n\n## Executables\n\nNone.\n", encoding="utf-8")
    assert len(package_readme_problems(pkg, tmp_path)) == 2
    assert packages(tmp_path) == [pkg]


def test_a_mention_of_a_foreign_document_is_found(tmp_path):
    files = []
    (tmp_path / "docs").mkdir()
    (tmp_path / "docs" / "model.md").write_text("# Model\n", encoding="utf-8")
    for name, text in (("a.py", '"""As NOTES.md IV.2 says."""\n'),
                       ("b.yaml", "# see ../private/x\n"),
                       ("c.md", "Read PLAN.md\n"),
                       ("docs/e.md", "the lab's own words, model.md, ../docs/model.md\n")):
        (tmp_path / name).write_text(text, encoding="utf-8")
        files.append(tmp_path / name)
    found = foreign_mentions(files, tmp_path)
    assert [f.split(":")[0] for f in found] == ["a.py", "b.yaml", "c.md"], found


def test_a_large_readme_is_found(tmp_path):
    big, small = tmp_path / "README.md", tmp_path / "x" / "README.md"
    small.parent.mkdir()
    big.write_text("x" * README_LIMIT, encoding="utf-8")
    small.write_text("x" * (README_LIMIT - 1), encoding="utf-8")
    assert size_problems([big, small], tmp_path) == [
        f"README.md: {README_LIMIT} bytes, must stay under {README_LIMIT}"]


# -- the repository ----------------------------------------------------------------------

def test_links_and_images_resolve():
    files = documentation(ROOT)
    assert ROOT / "README.md" in files
    problems = [p for f in files for p in link_problems(f, ROOT)]
    assert not problems, "broken links:\n" + "\n".join(problems)


def test_no_mention_of_documents_the_repository_does_not_have():
    files = [f for f in tracked_files(ROOT)
             if f.suffix in SEARCHED_SUFFIXES and f.resolve() != THIS and f.is_file()]
    assert files, "no files found to search"
    found = foreign_mentions(files, ROOT)
    assert not found, ("mentions of documents outside this repository, which a user of "
                       "it does not have (write the content in docs/ and link to it):\n"
                       + "\n".join(found))


def test_readmes_stay_short():
    readmes = [f for f in documentation(ROOT) if f.name == "README.md"]
    problems = size_problems(readmes, ROOT)
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("package", [p.name for p in packages(ROOT)])
def test_each_package_has_a_readme_with_its_sections(package):
    problems = package_readme_problems(ROOT / package, ROOT)
    assert not problems, "\n".join(problems)


#: A test named in a document: `test_file.py::test_name` (a parametrization left out).
TEST_REFERENCE = re.compile(r"`(test_[\w]+\.py)(?:::(test_\w+))?")


def missing_tests(text: str, tests_dir: Path) -> list[str]:
    """The `file::test` references of text whose file or test function does not exist."""
    missing = []
    for file, name in TEST_REFERENCE.findall(text):
        path = tests_dir / file
        if not path.is_file():
            missing.append(file)
        elif name and not re.search(rf"^def {re.escape(name)}\(", path.read_text(), re.M):
            missing.append(f"{file}::{name}")
    return missing


def test_a_promise_naming_a_test_that_is_not_there_is_found(tmp_path):
    (tmp_path / "test_a.py").write_text("def test_kept():\n    pass\n")
    text = "| kept | `test_a.py::test_kept` |\n| gone | `test_a.py::test_gone`, `test_b.py` |"
    assert missing_tests(text, tmp_path) == ["test_a.py::test_gone", "test_b.py"]


def test_every_safety_promise_names_tests_that_exist():
    text = (ROOT / "docs" / "safety.md").read_text()
    table = text.split("## Promises and the tests that keep them", 1)[1]
    assert TEST_REFERENCE.search(table), "the promises table names no test"
    assert missing_tests(table, ROOT / "test") == []


# -- the commands the documents show -------------------------------------------------

def test_a_command_heli_would_refuse_is_found():
    from docs_commands import heli_commands, refused

    text = ("```bash\nheli analyze --compare-sim      # no bag\nheli sim part2_pd \\\n"
            "    --duration 5 > out.txt\n$ heli nosuchverb x &\n```\n\n"
            "heli up ignored outside a block\n```\nheli check: FAIL (output)\n```\n")
    commands = heli_commands(text)
    assert commands == ["heli analyze --compare-sim", "heli sim part2_pd --duration 5",
                        "heli nosuchverb x"]
    assert [c for c, _ in refused(commands)] == ["heli analyze --compare-sim",
                                                 "heli nosuchverb x"]


def test_every_heli_command_the_documents_show_parses_as_typed():
    """Each `heli ...` line of a shell block in README.md, the package and example
    READMEs and docs/*.md is one heli's own parser takes (a verb that exists, its
    required arguments given, no option it lacks)."""
    from docs_commands import heli_commands, refused

    files = documentation(ROOT) + sorted((ROOT / "examples").glob("*/README.md"))
    bad, seen = [], 0
    for f in files:
        commands = heli_commands(f.read_text())
        seen += len(commands)
        bad += [f"{f.relative_to(ROOT)}: {c}: {why}" for c, why in refused(commands)]
    assert seen > 50
    assert not bad, "\n".join(bad)


@pytest.fixture(scope="module")
def flown_bag(tmp_path_factory):
    """One lockstep run of part3_lqr_integral flown offline: the bag every doc command
    that reads a run gets in its place (heli sim's bag is the node graph's)."""
    import contextlib
    import io

    from heli_bringup.cli import main

    bag = tmp_path_factory.mktemp("docs") / "p3i"
    with contextlib.redirect_stdout(io.StringIO()):
        assert main(["sim", "part3_lqr_integral", "--record", str(bag)]) == 0
    return bag


def test_a_doc_command_that_fails_is_found_and_one_not_run_says_why(tmp_path, flown_bag):
    from docs_commands import not_run, run_in

    (tmp_path / "config").symlink_to(ROOT / "config")
    assert run_in(tmp_path, "heli analyze runs/mine", ROOT, flown_bag) is None
    assert (tmp_path / "analysis-mine" / "metrics.json").is_file()
    failed = run_in(tmp_path, "heli design config/no_such.yaml", ROOT, flown_bag)
    assert failed is not None and failed.startswith("exit 2") and "no_such" in failed
    assert "node graph" in not_run("heli up part3_lqr --record runs/p3")
    assert run_in(tmp_path, "heli up part3_lqr --record runs/p3", ROOT, flown_bag) is None
    assert (tmp_path / "runs/p3/metadata.yaml").is_file()  # the recorded run's stand-in
    assert not_run("heli design config/part3_lqr.yaml") is None


def test_every_cheap_heli_command_the_documents_show_runs(tmp_path, flown_bag):
    """Each document's `heli ...` lines run in order in a directory of its own (config/
    there as in the repository), but those NOT_RUN says why not, and once per shape (a
    command like one run before but for its paths); a run one reads that no command
    made (a `heli up --record`, or none shown) is the shared bag."""
    from docs_commands import heli_commands, not_run, run_in, shape

    files = documentation(ROOT) + sorted((ROOT / "examples").glob("*/README.md"))
    bad, ran = [], set()
    for i, f in enumerate(files):
        cwd = tmp_path / f"doc{i}"
        cwd.mkdir()
        (cwd / "config").symlink_to(ROOT / "config")
        for command in heli_commands(f.read_text()):
            if shape(command) in ran:
                continue
            why = run_in(cwd, command, ROOT, flown_bag)
            if why:
                bad.append(f"{f.relative_to(ROOT)}: {command}: {why}")
            elif not_run(command) is None:
                ran.add(shape(command))
    assert len(ran) >= 20
    assert not bad, "\n".join(bad)

"""The one TOML line scanner (``_toml.key_lines``) behind the recipes' and the jobs files'
errors that name a line."""

import pytest

import fiberfill as ff
from fiberfill._toml import key_lines
from fiberfill.beyond.mixture import parse_recipe

DOC = """\
# a jobs file or a recipe
name = "x"   # a top-level key
"quoted key" = 1

[defaults]
length = 4.0
'single' = 2

[[job]]
name = "a"
[[job]]   # the second [job]
seed = 3
[[other]]
k = 1
[ "sweep" ]
radius = [0.1, 0.2]
"""


def test_tables_keys_and_numbered_arrays():
    lines = key_lines(DOC, arrays=("job",))
    assert lines[("name",)] == 2 and lines[("quoted key",)] == 3
    assert lines[("defaults",)] == 5 and lines[("defaults", "single")] == 7
    assert lines[("job", 0)] == 9 and lines[("job", 0, "name")] == 10
    assert lines[("job", 1)] == 11 and lines[("job", 1, "seed")] == 12
    assert lines[("other",)] == 13 and lines[("other", "k")] == 14
    assert lines[("sweep", "radius")] == 16


def test_a_recipe_with_a_quoted_kind_header_names_the_line():
    text = 'name = "q"\n[["kind"]]\nname = "a"\nradius = -1.0\n'
    with pytest.raises(ff.FiberfillError, match="line 4.*radius"):
        parse_recipe(text)

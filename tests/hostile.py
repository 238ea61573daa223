"""Hypothesis strategies for hostile input, shared by the tests of every input surface (issue 12):
NaN, infinities, null, huge and tiny numbers, negative, wrong types, empty and unicode strings."""
from __future__ import annotations

import math

from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

# Fast enough for CI: every surface's property runs this many examples (see each test).
SURFACE = settings(max_examples=200, deadline=None, database=None,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])

SPECIAL_NUMBERS = [math.nan, math.inf, -math.inf, 1e308, -1e308, 1.7976931348623157e308, 5e-324, -0.0, 0, -1,
                   2 ** 31, -2 ** 31 - 1, 2 ** 63, 10 ** 400, 3.5e38, 65535, 65536, 1e-9, 90.0000001]

# Characters drawn from a fixed alphabet (st.text's full-unicode charmap costs ~15 s to build once):
# ASCII, controls, and the unicode that fools parsers (digits of other scripts, bidi override, infinity).
ALPHABET = [chr(c) for c in range(32, 127)] + ["\x00", "\t", "\n", "\r", "\u202e", "\uff11", "\u0661", "\u221e",
                                               "\u00e9", "\U0001d7d9", "\ufffd", "\u2028"]
text = st.text(alphabet=st.sampled_from(ALPHABET), max_size=12)
numbers = st.one_of(st.sampled_from(SPECIAL_NUMBERS), st.floats(allow_nan=True, allow_infinity=True),
                    st.integers(min_value=-10 ** 30, max_value=10 ** 30))
values = st.one_of(numbers, st.none(), st.booleans(), text,
                   st.lists(st.none(), max_size=3), st.dictionaries(st.sampled_from("abc"), st.none(), max_size=2))
SPECIAL_TEXT = ["nan", "-nan", "NaN", "inf", "-inf", "infinity", "1e309", "-1e309", "1e-400", "0", "-0", "-1",
                "1e9", "", " ", "0x10", "1_000", "\u0661", "\uff11", "\u221e", "1,5", "--", "2147483648",
                "x" * 5000, "a\x00.toml", "-h"]
option_text = st.one_of(st.sampled_from(SPECIAL_TEXT), numbers.map(repr), text)

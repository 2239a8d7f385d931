from fractions import Fraction

import pytest

from marinesnow.clips.timecode import format_time, parse_time


@pytest.mark.parametrize("text,expected", [
    ("00:00:07.300", Fraction(73, 10)),
    ("01:02:03.004", Fraction(3723004, 1000)),
    ("2:39:00", Fraction(2 * 3600 + 39 * 60)),
    ("05:30.5", Fraction(3305, 10)),
    ("12.25", Fraction(49, 4)),
    (7.3, Fraction(73, 10)),
    (90, Fraction(90)),
])
def test_parse_time_is_exact(text, expected):
    assert parse_time(text) == expected


@pytest.mark.parametrize("bad", ["", "abc", "1:2:3:4", "00:61:00", "00:00:75", -1, "-3", True, None])
def test_parse_time_rejects(bad):
    with pytest.raises(ValueError):
        parse_time(bad)


def test_format_roundtrip():
    for t in ["00:00:00.000", "00:59:59.999", "02:39:00.040"]:
        assert format_time(parse_time(t)) == t

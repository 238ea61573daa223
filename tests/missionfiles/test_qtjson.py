"""Qt's JSON text: the layout QGroundControl writes, so read-and-write-back keeps the bytes."""
from __future__ import annotations

import json
import math

from habc_mission.missionfiles.qtjson import dumps_qt

# Typed as QGroundControl saves it (QJsonDocument::Indented): sorted keys, empty arrays on two lines,
# integral doubles without a decimal point, NaN as null.
QT_TEXT = """{
    "a": [
    ],
    "b": {
    },
    "mission": {
        "cruiseSpeed": 15,
        "items": [
            {
                "Altitude": 20,
                "autoContinue": true,
                "params": [
                    0,
                    -0.5,
                    null,
                    47.63311996,
                    1e-07
                ],
                "type": "SimpleItem"
            }
        ]
    },
    "name": "Ä \\"quoted\\""
}
"""


def test_qt_text_round_trips_byte_for_byte():
    assert dumps_qt(json.loads(QT_TEXT)) == QT_TEXT


def test_numbers_as_qt_prints_them():
    assert dumps_qt([20.0, 2.5, math.nan, 3, 1e20]) == "[\n    20,\n    2.5,\n    null,\n    3,\n    1e+20\n]\n"

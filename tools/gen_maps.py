#!/usr/bin/env python3
"""Writes the two generated CaPE maps, fleet_configs/maps/parking_lot_large.toml and
fleet_configs/maps/warehouse.toml, and their fleets, fleet_configs/parking_lot_large_24car.toml
and fleet_configs/warehouse_3car.toml.

Run from anywhere: python3 tools/gen_maps.py [FLEET_CONFIGS_DIR]   (default: the repository's
fleet_configs/, beside this file's tools/ folder).

Before writing, it checks every map it builds the way the loader and the simulator do
(obstacles inside the map and not overlapping, every place's 450 x 200 footprint at least the
safety margin 30 from every obstacle and the map boundary) and refuses to write a map that
fails. The design numbers are those of maps/parking_lot.toml: car 450 x 200, safety margin
30, separation 60, spinning in place sweeps a circle of radius 246; bays 320 x 560; aisles
630 (east-west) and 650 (north-south).
"""

import os
import random
import sys

CAR_L, CAR_W = 450, 200
MARGIN = 30
SEPARATION = 60
SPIN_R = 246

# ------------------------------------------------------------------------------------------
# Helpers
# ------------------------------------------------------------------------------------------


def footprint(pose):
    """Axis-aligned footprint (x0, y0, x1, y1) of a pose whose heading is a multiple of 90."""
    x, y, th = pose
    th = th % 180
    assert th in (0, 90), pose
    hl, hw = (CAR_L / 2, CAR_W / 2) if th == 0 else (CAR_W / 2, CAR_L / 2)
    return (x - hl, y - hw, x + hl, y + hw)


def rect_box(r):
    x, y, w, h = r
    return (x, y, x + w, y + h)


def box_gap(a, b):
    """Euclidean distance between two axis-aligned boxes (0 when they touch or overlap)."""
    dx = max(0, max(a[0], b[0]) - min(a[2], b[2]))
    dy = max(0, max(a[1], b[1]) - min(a[3], b[3]))
    return (dx * dx + dy * dy) ** 0.5


def box_overlap_area(a, b):
    dx = min(a[2], b[2]) - max(a[0], b[0])
    dy = min(a[3], b[3]) - max(a[1], b[1])
    return dx * dy if dx > 0 and dy > 0 else 0


def check_map(m):
    """The loader's checks, plus the footprint clearance of every place."""
    W, H = m["width"], m["height"]
    items = [it for sec in m["sections"] for it in sec["items"]]
    m = dict(obstacles=[it for it in items if "rect" in it],
             places=[it for it in items if "pose" in it])
    names = set()
    boxes = []
    for o in m["obstacles"]:
        assert o["name"] not in names, o["name"]
        names.add(o["name"])
        b = rect_box(o["rect"])
        assert 0 <= b[0] and b[2] <= W and 0 <= b[1] and b[3] <= H, o
        for other, ob in boxes:
            assert box_overlap_area(b, ob) == 0, (o["name"], other)
        boxes.append((o["name"], b))
    for p in m["places"]:
        assert p["name"] not in names, p["name"]
        names.add(p["name"])
        fp = footprint(p["pose"])
        edge = min(fp[0], fp[1], W - fp[2], H - fp[3])
        assert edge >= MARGIN, (p["name"], "boundary", edge)
        for other, ob in boxes:
            g = box_gap(fp, ob)
            assert g >= MARGIN, (p["name"], other, g)
    # No two places' footprints touch (so any two can be occupied at once).
    ps = m["places"]
    for i in range(len(ps)):
        for j in range(i):
            g = box_gap(footprint(ps[i]["pose"]), footprint(ps[j]["pose"]))
            assert g >= SEPARATION, (ps[i]["name"], ps[j]["name"], g)


def fmt_num(v):
    return str(int(v)) if float(v).is_integer() else str(v)


def write_map(path, m):
    check_map(m)
    out = [m["header"].rstrip("\n"), ""]
    out.append(f'name = "{m["name"]}"')
    out.append(f"width = {m['width']}")
    out.append(f"height = {m['height']}")
    out.append("units_per_meter = 100")
    for sec in m["sections"]:
        out.append("")
        if sec.get("comment"):
            out.extend("# ---- " + line for line in sec["comment"])
        for item in sec["items"]:
            out.append("")
            if "rect" in item:
                out.append("[[obstacle]]")
                out.append(f'name = "{item["name"]}"')
                out.append(f'kind = "{item["kind"]}"')
                val = "[" + ", ".join(fmt_num(v) for v in item["rect"]) + "]"
                line = f"rect = {val}"
            else:
                out.append("[[place]]")
                out.append(f'name = "{item["name"]}"')
                out.append(f'kind = "{item["kind"]}"')
                val = "[" + ", ".join(fmt_num(v) for v in item["pose"]) + "]"
                line = f"pose = {val}"
            if item.get("note"):
                line = f"{line:<34} # {item['note']}"
            out.append(line)
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def section(comment, items):
    return {"comment": comment, "items": items}


# ------------------------------------------------------------------------------------------
# parking_lot_large
# ------------------------------------------------------------------------------------------

BAY_W, BAY_D = 320, 560
AISLE_EW, AISLE_NS = 630, 650
FENCE = 30
CURB = 40
MEDIAN = 40
VERGE = 230
BAYS_PER_BLOCK = 9

LOT_HEADER = """\
# A large surface lot, 79.3 m x 45 m in centimetres, built from the design numbers of
# maps/parking_lot.toml: four rows of bays in two double rows, each split into a west and an
# east block by a central cross aisle. Frame: origin top-left, +x right (east), +y down
# (south); headings in degrees, 0 = facing east, 90 = facing south, -90 = facing north.
#
# The car is 450 x 200 (length x width), safety margin 30, separation 60; spinning in place
# it sweeps a circle of radius 246. The design numbers below follow from it:
#   - bays 320 wide and 560 deep, perpendicular to their aisle: a car centred in a bay
#     clears its neighbours by 60 + 60 and the bay ends by 55;
#   - aisles 630 (east-west) and 650 (north-south) wide: two cars pass with care
#     (200 + 200 + 60 + 2*30 = 520) and a car can spin on the aisle's centre line
#     (2*246 + 2*30 = 552);
#   - each double row has a 40-wide median curb down its middle (the bays stay 560 deep),
#     so a car cannot cut through two facing free bays, and every block of a double row
#     (curbs, median and parked cars) is one island to drive round.
#
#  == fence, vv planted verge, c curb, m median, Cn charger, X1 exit. Not to scale.
#
#   x: 0   680 720        3600 3640  4290 4330       7210 7250        7930
# y 0  +===================================================================+  fence_north
#      |vvvvvvvvvvvvvvvvvvvvvvvvvvv island_north vvvvvvvvvvvvvvvvvvvvvvvvvvv|  verge 30..260
#  260 |              north aisle (centre line y = 575)                    |
#  890 |  west  +c+ R1 A: 9 bays +c+ central +c+ R1 B: 9 bays +c+  east    |  R1 face south
# 1450 |  cross |c|mmmmmmmmmmmmmm|c|  cross  |c|mmmmmmmmmmmmmm|c|  cross   |  median 1450..1490
# 1490 |  aisle |c| R2 A         |c|  aisle  |c| R2 B         |c|  aisle   |  R2 face north
# 2050 |        +-+--------------+-+         +-+--------------+-+          |
#      |              middle aisle (centre line y = 2365)                  |
# 2680 |        +c+ R3 A         +c+         +c+ R3 B         +c+          |  R3 face south
# 3240 |        |c|mmmmmmmmmmmmmm|c|         |c|mmmmmmmmmmmmmm|c|          |  median 3240..3280
# 3280 |        |c| R4 A         |c|         |c| R4 B         |c|          +  R4 face north;
# 3840 |        +-+--------------+-+         +-+--------------+-+             fence_east ends
#      |              south aisle (centre line y = 4155)                X1 -->  exit gap
# 4470 +===================================================================+  fence_south
#
# Cross aisles (650 wide): west x 30..680 (centre 355), central x 3640..4290 (centre 3965),
# east x 7250..7900 (centre 7575). East-west aisles (630 wide): north y 260..890 (centre
# 575), middle y 2050..2680 (centre 2365), south y 3840..4470 (centre 4155).
# Bay columns (the same x in every row): block A column i (1..9) spans
# x = 720 + 320(i-1) .. 1040 + 320(i-1), centre x = 880, 1200, ..., 3440; block B column i
# spans x = 4330 + 320(i-1) .. 4650 + 320(i-1), centre x = 4490, 4810, ..., 7050.
# Rows: R1 y 890..1450 (centre 1170), R2 y 1490..2050 (centre 1770), R3 y 2680..3240
# (centre 2960), R4 y 3280..3840 (centre 3560).
# A place's pose is the centre of its bay, facing into the bay (the way a car drives in).
# 72 bays: 12 hold a parked car (450 x 200, centred in its bay), all at the ends of the
# blocks, by a curb (R1 A1 A9 B1, R2 A9 B1 B9, R3 A1 A9 B1, R4 A9 B1 B9), so no two free bays
# of a row have a parked car between them. The other 60 are places: P01..P56 (parking) and
# C1..C4 (chargers, at R1 B9, R2 A1, R3 B9, R4 A1), numbered row by row, west to east. X1 is
# the exit, in the south aisle at the east gap, facing out.
"""


def parking_lot_large():
    W = FENCE + 3 * AISLE_NS + 4 * CURB + 2 * BAYS_PER_BLOCK * BAY_W + FENCE  # 7930
    y_aisle_n = FENCE + VERGE  # 260
    y_r1 = y_aisle_n + AISLE_EW  # 890
    y_m1 = y_r1 + BAY_D  # 1450
    y_r2 = y_m1 + MEDIAN  # 1490
    y_aisle_m = y_r2 + BAY_D  # 2050
    y_r3 = y_aisle_m + AISLE_EW  # 2680
    y_m2 = y_r3 + BAY_D  # 3240
    y_r4 = y_m2 + MEDIAN  # 3280
    y_aisle_s = y_r4 + BAY_D  # 3840
    y_fence_s = y_aisle_s + AISLE_EW  # 4470
    H = y_fence_s + FENCE  # 4500
    assert (W, H) == (7930, 4500), (W, H)

    x_curb_aw = FENCE + AISLE_NS  # 680
    x_a = x_curb_aw + CURB  # 720
    x_curb_ae = x_a + BAYS_PER_BLOCK * BAY_W  # 3600
    x_curb_bw = x_curb_ae + CURB + AISLE_NS  # 4290
    x_b = x_curb_bw + CURB  # 4330
    x_curb_be = x_b + BAYS_PER_BLOCK * BAY_W  # 7210
    x_fence_e = x_curb_be + CURB + AISLE_NS  # 7900
    assert x_fence_e == W - FENCE

    fences = [
        dict(name="fence_north", kind="fence", rect=[0, 0, W, FENCE]),
        dict(name="fence_south", kind="fence", rect=[0, y_fence_s, W, FENCE]),
        dict(name="fence_west", kind="fence", rect=[0, FENCE, FENCE, y_fence_s - FENCE]),
        dict(
            name="fence_east",
            kind="fence",
            rect=[x_fence_e, FENCE, FENCE, y_aisle_s - FENCE],
            note=f"y 30..{y_aisle_s}; below it the exit gap",
        ),
    ]
    verge = [
        dict(
            name="island_north",
            kind="island",
            rect=[FENCE, FENCE, W - 2 * FENCE, VERGE],
            note=f"planted verge, y 30..{y_aisle_n}",
        )
    ]
    curbs = []
    medians = []
    for dname, y0, ym in (("d1", y_r1, y_m1), ("d2", y_r3, y_m2)):
        for block, xw, xe, xb in (
            ("a", x_curb_aw, x_curb_ae, x_a),
            ("b", x_curb_bw, x_curb_be, x_b),
        ):
            curbs.append(
                dict(
                    name=f"curb_{dname}{block}_west",
                    kind="curb",
                    rect=[xw, y0, CURB, 2 * BAY_D + MEDIAN],
                    note=f"west end of {dname.upper()} block {block.upper()}",
                )
            )
            curbs.append(
                dict(
                    name=f"curb_{dname}{block}_east",
                    kind="curb",
                    rect=[xe, y0, CURB, 2 * BAY_D + MEDIAN],
                    note=f"east end of {dname.upper()} block {block.upper()}",
                )
            )
            medians.append(
                dict(
                    name=f"median_{dname}{block}",
                    kind="curb",
                    rect=[xb, ym, BAYS_PER_BLOCK * BAY_W, MEDIAN],
                    note=f"{dname.upper()} block {block.upper()}, y {ym}..{ym + MEDIAN}",
                )
            )

    # Rows: (name, top y, heading into the bay).
    rows = [("R1", y_r1, 90), ("R2", y_r2, -90), ("R3", y_r3, 90), ("R4", y_r4, -90)]
    # Parked cars only at the ends of the blocks (by a curb): no two free bays of a row are
    # then separated by a parked car, so every free bay's neighbours are reached along the
    # row's aisle without a detour (with a parked car between two free bays the planner
    # often finds only the long way round the block, or nothing, within its budget).
    parked = {
        ("R1", "A", 1), ("R1", "A", 9), ("R1", "B", 1),
        ("R2", "A", 9), ("R2", "B", 1), ("R2", "B", 9),
        ("R3", "A", 1), ("R3", "A", 9), ("R3", "B", 1),
        ("R4", "A", 9), ("R4", "B", 1), ("R4", "B", 9),
    }
    chargers = {("R1", "B", 9), ("R2", "A", 1), ("R3", "B", 9), ("R4", "A", 1)}
    cars = []
    places = []
    n_car = n_p = n_c = 0
    for row, y0, heading in rows:
        cy = y0 + BAY_D // 2
        for block, xb in (("A", x_a), ("B", x_b)):
            for col in range(1, BAYS_PER_BLOCK + 1):
                bx = xb + BAY_W * (col - 1)
                cx = bx + BAY_W // 2
                where = f"{row} {block}{col}, x {bx}..{bx + BAY_W}"
                if (row, block, col) in parked:
                    n_car += 1
                    cars.append(
                        dict(
                            name=f"parked_car_{n_car}",
                            kind="parked_car",
                            rect=[cx - CAR_W // 2, cy - CAR_L // 2, CAR_W, CAR_L],
                            note=where,
                        )
                    )
                elif (row, block, col) in chargers:
                    n_c += 1
                    places.append(
                        dict(name=f"C{n_c}", kind="charging", pose=[cx, cy, heading],
                             note=f"{row} {block}{col}, charger")
                    )
                else:
                    n_p += 1
                    places.append(
                        dict(name=f"P{n_p:02d}", kind="parking", pose=[cx, cy, heading],
                             note=f"{row} {block}{col}")
                    )
    exit_x = W - 75 - CAR_L // 2  # the car's front 75 from the open edge, as in parking_lot
    y_s = y_aisle_s + AISLE_EW // 2
    places.append(
        dict(name="X1", kind="exit", pose=[exit_x, y_s, 0],
             note="the exit: south aisle at the east gap, facing out")
    )
    assert (n_car, n_p, n_c) == (12, 56, 4)

    m = dict(
        name="parking_lot_large",
        width=W,
        height=H,
        header=LOT_HEADER,
        sections=[
            section(
                [f"Perimeter fences (30 thick). The east fence stops at y = {y_aisle_s}, leaving the south",
                 f"aisle open to the east: the exit gap, y {y_aisle_s}..{y_fence_s}."],
                fences,
            ),
            section(["A planted verge along the north fence, the full width of the lot."], verge),
            section(["Curbs closing the ends of each double row's blocks (40 wide, the full 1160 depth)."],
                    curbs),
            section(["Median curbs down the middle of each double row's blocks (40 wide), between the",
                     "back ends of the facing bays."], medians),
            section(["Parked cars (each 200 x 450 centred in its bay)."], cars),
            section(
                ["Places. R1 and R3 bays open north onto the north and middle aisles (face south, 90);",
                 "R2 and R4 bays open south onto the middle and south aisles (face north, -90). Every",
                 "bay's aisle mouth (its aisle's centre line, in line with the bay) leaves room to spin",
                 "in place."],
                places,
            ),
        ],
    )
    return m


# ------------------------------------------------------------------------------------------
# warehouse
# ------------------------------------------------------------------------------------------

WALL = 50

WAREHOUSE_HEADER = """\
# A warehouse floor, 50 m x 35.5 m in centimetres, for car-sized robots (450 x 200, safety
# margin 30, separation 60, spinning in place sweeps a circle of radius 246). Frame: origin
# top-left, +x right (east), +y down (south); headings in degrees, 0 = facing east,
# 90 = facing south, -90 = facing north.
#
# Three long shelf racks (x 800..3800, 150 deep, each split in two by a pillar) run east-west
# between four aisles 750 wide. The design numbers:
#   - a robot spins on an aisle's centre line (2*246 + 2*30 = 552) and two pass
#     (200 + 200 + 60 + 2*30 = 520);
#   - a pick/drop station is a pose in its aisle, heading along it, 290 from one side (the
#     north wall or the rack to the north in aisles 1-3, the south wall in aisle 4): far
#     enough from that side to spin in place there (246 + 30 = 276), and a robot parked
#     there leaves a 360 lane on the other side, where another passes (200 + 60 + 30 = 290);
#   - cross aisles at both ends: the west cross aisle x 50..800 (750 wide) and the east
#     staging lane x 3800..4460 (660 wide, between the rack ends and the docks);
#   - aisles 1-3 end at a charging dock at the east wall (the robot on the aisle's centre
#     line, its nose 40 from the wall, reached straight from the staging lane); aisle 4 ends
#     at the exit, a gap in the east wall.
#
# The loader's obstacle kinds are fence | curb | parked_car | pillar | building |
# unreachable | island: the walls are kind "fence" (a fence or wall) and the shelf racks kind
# "building"; their names say what they are (wall_*, shelf_*).
#
#  ## wall, [==] shelf rack, o pillar, Sn station, Dn dock (charger), X1 exit. Not to scale.
#
#   x: 0 50         800          2260 2340          3800    4460  4950 5000
# y 0  ###################################################################  wall_north
#      #            S01       S02              S03       S04              #  stations y 340
#      #            aisle 1 (centre line y = 425)                   D1 -> #
#  800 #  west      [====== shelf_1a =====]o[===== shelf_1b =====]    o   #  rack 1 800..950
#      #  cross     S05       S06              S07       S08              #  stations y 1240
#      #  aisle     aisle 2 (centre line y = 1325)        staging   D2 -> #
# 1700 #            [====== shelf_2a =====]o[===== shelf_2b =====] lane o #  rack 2 1700..1850
#      #            S09       S10              S11       S12              #  stations y 2140
#      #            aisle 3 (centre line y = 2225)                  D3 -> #
# 2600 #            [====== shelf_3a =====]o[===== shelf_3b =====]    o   #  rack 3 2600..2750
#      #            aisle 4 (centre line y = 3125)                  X1 -->   exit gap
#      #            S13       S14              S15       S16              #  stations y 3210
# 3500 ###################################################################  wall_south
#
# Aisles (750 wide): 1 y 50..800, 2 y 950..1700, 3 y 1850..2600, 4 y 2750..3500. Rack N:
# shelf_Na x 800..2260, pillar_N x 2260..2340 (80 x 80 on the rack's centre line), shelf_Nb
# x 2340..3800. Stations in every aisle at x 1150, 1900, 2700, 3450. The exit gap in the
# east wall is y 2750..3500 (aisle 4); X1 is just inside it, facing out.
"""


def warehouse():
    W, H = 5000, 3550
    aisle = 750
    rack_d = 150
    x_rack0, x_rack1 = 800, 3800
    pillar = 80
    station_off = 290  # station centre from the side it sits by (>= 246 + 30, to spin)
    x_mid = (x_rack0 + x_rack1) // 2  # 2300
    aisles = []  # (top, bottom)
    racks = []
    y = WALL
    for i in range(4):
        aisles.append((y, y + aisle))
        y += aisle
        if i < 3:
            racks.append((y, y + rack_d))
            y += rack_d
    assert y == H - WALL, y
    gap = aisles[3]  # the exit gap in the east wall
    x_dock = W - WALL - 40 - CAR_L // 2  # 4685: the nose 40 from the east wall
    x_lane = (x_rack1, x_dock - CAR_L // 2)  # the staging lane, 3800..4460

    walls = [
        dict(name="wall_north", kind="fence", rect=[0, 0, W, WALL]),
        dict(name="wall_south", kind="fence", rect=[0, H - WALL, W, WALL]),
        dict(name="wall_west", kind="fence", rect=[0, WALL, WALL, H - 2 * WALL]),
        dict(name="wall_east", kind="fence", rect=[W - WALL, WALL, WALL, gap[0] - WALL],
             note=f"y 50..{gap[0]}; below it the exit gap"),
    ]
    shelves = []
    pillars = []
    for i, (y0, y1) in enumerate(racks, start=1):
        shelves.append(dict(name=f"shelf_{i}a", kind="building",
                            rect=[x_rack0, y0, x_mid - pillar // 2 - x_rack0, rack_d],
                            note=f"rack {i}, x {x_rack0}..{x_mid - pillar // 2}, y {y0}..{y1}"))
        shelves.append(dict(name=f"shelf_{i}b", kind="building",
                            rect=[x_mid + pillar // 2, y0, x_rack1 - x_mid - pillar // 2, rack_d],
                            note=f"rack {i}, x {x_mid + pillar // 2}..{x_rack1}, y {y0}..{y1}"))
        cy = (y0 + y1) // 2
        pillars.append(dict(name=f"pillar_{i}", kind="pillar",
                            rect=[x_mid - pillar // 2, cy - pillar // 2, pillar, pillar],
                            note=f"between shelf_{i}a and shelf_{i}b"))
    # Building columns in the dock zone, on the rack lines, clear of the staging lane.
    for i, (y0, y1) in enumerate(racks, start=1):
        cy = (y0 + y1) // 2
        pillars.append(dict(name=f"pillar_{i + 3}", kind="pillar",
                            rect=[4650, cy - pillar // 2, pillar, pillar],
                            note=f"dock zone, on rack {i}'s line"))

    places = []
    n = 0
    for i, (y0, y1) in enumerate(aisles, start=1):
        if i == 4:
            sy, side = y1 - station_off, "by the south wall"
        elif i == 1:
            sy, side = y0 + station_off, "by the north wall"
        else:
            sy, side = y0 + station_off, f"by rack {i - 1}"
        for sx in (1150, 1900, 2700, 3450):
            n += 1
            places.append(dict(name=f"S{n:02d}", kind="parking", pose=[sx, sy, 0],
                               note=f"aisle {i}, station {side}"))
    for i in range(1, 4):
        y0, y1 = aisles[i - 1]
        places.append(dict(name=f"D{i}", kind="charging", pose=[x_dock, (y0 + y1) // 2, 0],
                           note=f"charging dock at the east end of aisle {i}"))
    places.append(dict(name="X1", kind="exit",
                       pose=[W - 75 - CAR_L // 2, (gap[0] + gap[1]) // 2, 0],
                       note="the exit: aisle 4 at the east wall gap, facing out"))

    # Design checks: aisles wide enough; every station can spin in place; a robot parked at
    # a station leaves a lane another can pass in.
    spin = SPIN_R + MARGIN
    assert aisle >= 2 * spin and aisle >= 2 * CAR_W + SEPARATION + 2 * MARGIN
    assert x_rack0 - WALL >= 2 * spin and x_lane[1] - x_lane[0] >= 2 * spin
    assert station_off >= spin
    assert aisle - station_off - CAR_W // 2 >= SEPARATION + CAR_W + MARGIN

    return dict(
        name="warehouse",
        width=W,
        height=H,
        header=WAREHOUSE_HEADER,
        sections=[
            section([f"Outer walls (50 thick). The east wall stops at y = {gap[0]}, leaving aisle 4 open",
                     f"to the east: the exit gap, y {gap[0]}..{gap[1]}."], walls),
            section(["Shelf racks (150 deep), two per rack line, x 800..3800."], shelves),
            section(["Pillars (80 x 80): one in each rack line between its two shelves, and one on each",
                     "rack line in the dock zone at the east wall."], pillars),
            section(["Places. Stations face east (0) along their aisle; docks face east into the east",
                     "wall; the exit faces out of the gap."], places),
        ],
    )


# ------------------------------------------------------------------------------------------
# Fleets
# ------------------------------------------------------------------------------------------

FLEET_COMMON = """\
[world]
max_steps = {max_steps}
trigger_radius = 700         # a peer this close (map units) triggers a negotiation
cooldown_steps = 3           # no new session among the same members for 3 steps
step_hz = 5                  # live steps per second (kinematic bodies, real-time mode)
max_hold_steps = 10          # a vehicle held this long re-opens negotiation
seed = 0

[vehicle]
footprint = [450, 200]       # length, width (cm)
max_step = 150               # longest move in one step
safety_margin = 30           # to obstacles and the map boundary
separation = 60              # between two vehicles' footprints

[language]
backend = "offline"          # offline | openai: the default for every step
# program = "openai"         # per-step overrides: utterance, goal, instruction, program
# [language.openai]          # needed when any step uses openai
# base_url = "http://127.0.0.1:11434/v1"
# model = "qwen2.5vl:7b"
# api_key_env = "OPENAI_API_KEY"   # the variable's name, never the key
# timeout_s = 30
# max_retries = 2
# temperature = 0.0
# max_tokens = 512
# images = true
"""


def write_fleet(path, header, fleet, map_rel, max_steps, agents, places):
    out = [header.rstrip("\n"), "", f'fleet = "{fleet}"', f'map = "{map_rel}"', ""]
    out.append(FLEET_COMMON.format(max_steps=max_steps).rstrip("\n"))
    notes = {p["name"]: p["note"] for p in places}
    for i, (s, g) in enumerate(agents, start=1):
        out.append("")
        out.append("[[agent]]")
        out.append(f'id = "car_{i}"')
        out.append(f"{'start = ' + chr(34) + s + chr(34):<28} # {notes[s]}")
        out.append(f"{'goal = ' + chr(34) + g + chr(34):<28} # {notes[g]}")
    with open(path, "w") as f:
        f.write("\n".join(out) + "\n")


def lot_agents(m):
    """24 distinct starts and 24 distinct goals, no goal a start; two goals are chargers and
    one is the exit. Seeded, so the file is the same on every run."""
    places = m["sections"][-1]["items"]
    bays = [p["name"] for p in places if p["kind"] == "parking"]
    chargers = [p["name"] for p in places if p["kind"] == "charging"]
    rng = random.Random(24)
    starts = rng.sample(bays, 24)
    rest = [b for b in bays if b not in starts]
    goals = rng.sample(rest, 21) + rng.sample(chargers, 2) + ["X1"]
    rng.shuffle(goals)
    return list(zip(starts, goals))


def main():
    here = os.path.dirname(os.path.abspath(__file__))
    if len(sys.argv) > 1:
        root = sys.argv[1]
    else:
        root = os.path.join(os.path.dirname(here), "fleet_configs")
    lot = parking_lot_large()
    wh = warehouse()
    write_map(os.path.join(root, "maps", "parking_lot_large.toml"), lot)
    write_map(os.path.join(root, "maps", "warehouse.toml"), wh)
    write_fleet(
        os.path.join(root, "parking_lot_large_24car.toml"),
        "# Twenty-four cars on the large parking lot (maps/parking_lot_large.toml), the benchmark\n"
        "# fleet: each leaves its own bay for a bay no car starts in (21 bays, 2 chargers and the\n"
        "# exit), drawn at random (seeded) by gen_maps.py, the script that wrote the map. Every aisle\n"
        "# and cross aisle sees traffic in both directions.",
        "lot_large", "maps/parking_lot_large.toml", 600, lot_agents(lot), lot["sections"][-1]["items"],
    )
    write_fleet(
        os.path.join(root, "warehouse_3car.toml"),
        "# Three robots on the warehouse floor (maps/warehouse.toml) whose routes share aisles:\n"
        "# car_1 goes from aisle 1 to aisle 3 and car_2 from aisle 3 to aisle 1, passing each other\n"
        "# in both aisles and, by their shortest routes, head-on in the west cross aisle (the east\n"
        "# way round is almost as short for car_2); car_3 leaves aisle 2 by the east staging lane\n"
        "# for the exit, past the east ends of aisles 3 and 4.",
        "warehouse", "maps/warehouse.toml", 400,
        [("S02", "S11"), ("S10", "S03"), ("S07", "X1")], wh["sections"][-1]["items"],
    )


if __name__ == "__main__":
    main()

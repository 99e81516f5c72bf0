#!/usr/bin/env python3
"""Reference Sun geometry on Mars from the JPL DE421 ephemeris, for mars-frames' tests.

Independent of the Rust code: the Sun's and Mars' positions come from DE421 (Folkner et al. 2008)
through `jplephem` (`pip install jplephem de421`); the IAU 2015 rotation of Mars (Archinal et al.
2018, Table 2, as in NAIF pck00011.tpc) and the paper's (li2004) are written out below; UTC -> TT uses the leap-second table
below (IERS Bulletin C), TT -> TDB the two-term Fairhead & Bretagnon formula (error < 30 us).

For each (name, UTC, planetocentric latitude, east longitude) it prints, with the Sun corrected
for light time and stellar aberration ("LT+S": the direction sunlight arrives from at Mars' centre)
and then the site's parallax:
  Ls (deg, SPICE LSPCN's definition: the Sun's longitude from Mars' vernal equinox, the x axis
  = pole x orbit normal, the normal from the geometric heliocentric state of Mars),
  sub-solar planetographic latitude (= the Sun's declination in the body frame) and
  planetocentric latitude, sub-solar east longitude, LTST at the site (12 h + hour angle / 15),
  azimuth (from north, clockwise) and elevation about the IAU ellipsoid normal at the site
  (a = 3396.19 km, b = 3376.20 km; the site on the ellipsoid at that planetocentric latitude),
  the heliocentric distance (AU), and the angle between the geometric and the LT+S Sun (deg).
Run: python3 sun_de421.py > sun_de421.txt
"""
import math

import de421
import numpy as np
from jplephem import Ephemeris

AU_KM = 149_597_870.700
C_KM_S = 299_792.458
A_KM, B_KM = 3396.19, 3376.20
# (first day of validity as MJD UTC, TAI-UTC seconds), 1972 onwards (IERS Bulletin C).
LEAPS = [(41317, 10), (41499, 11), (41683, 12), (42048, 13), (42413, 14), (42778, 15), (43144, 16),
         (43509, 17), (43874, 18), (44239, 19), (44786, 20), (45151, 21), (45516, 22), (46247, 23),
         (47161, 24), (47892, 25), (48257, 26), (48804, 27), (49169, 28), (49534, 29), (50083, 30),
         (50630, 31), (51179, 32), (53736, 33), (54832, 34), (56109, 35), (57204, 36), (57754, 37)]

CASES = [
    # (name, UTC, planetocentric lat deg, east lon deg)
    ("jezero-2021-09-15T0630", "2021-09-15T06:30:00", 18.4447, 77.4508),
    ("meridiani-2000-01-06T0000", "2000-01-06T00:00:00", -1.9462, 354.4734),
    ("gusev-2004-01-03T134631", "2004-01-03T13:46:31", -14.5718, 175.4785),
    ("gusev-2004-03-10T0200", "2004-03-10T02:00:00", -14.5718, 175.4785),
    ("meridiani-2005-06-20T1200", "2005-06-20T12:00:00", -1.9462, 354.4734),
    ("meridiani-2012-11-01T1500", "2012-11-01T15:00:00", -1.9462, 354.4734),
    ("jezero-2021-02-18T2055", "2021-02-18T20:55:00", 18.4447, 77.4508),
    ("jezero-2022-07-01T0900", "2022-07-01T09:00:00", 18.4447, 77.4508),
    ("jezero-2023-01-08T0353", "2023-01-08T03:53:04", 18.4447, 77.4508),
    ("gale-2016-09-01T1800", "2016-09-01T18:00:00", -4.5895, 137.4417),
    ("north-2030-05-05T0000", "2030-05-05T00:00:00", 68.2188, 234.2508),
    ("south-1999-11-20T1000", "1999-11-20T10:00:00", -76.0, 195.0),
]


def utc_to_tdb_jd(utc):
    date, time = utc.split("T")
    y, mo, d = (int(x) for x in date.split("-"))
    hh, mm, ss = time.split(":")
    # MJD of the date (Fliegel & Van Flandern).
    a = (14 - mo) // 12
    yy, m2 = y + 4800 - a, mo + 12 * a - 3
    jdn = d + (153 * m2 + 2) // 5 + 365 * yy + yy // 4 - yy // 100 + yy // 400 - 32045
    mjd = jdn - 2400001
    leap = [s for (m, s) in LEAPS if m <= mjd][-1]
    day_s = int(hh) * 3600 + int(mm) * 60 + float(ss) + leap + 32.184
    jd_tt = mjd + 2400000.5 + day_s / 86400.0
    g = math.radians(357.53 + 0.98560028 * (jd_tt - 2451545.0))
    tdb_minus_tt = 0.001657 * math.sin(g) + 0.000014 * math.sin(2 * g)
    return jd_tt + tdb_minus_tt / 86400.0


def iau2015(jd_tdb):
    d = jd_tdb - 2451545.0
    t = d / 36525.0
    s = lambda deg: math.sin(math.radians(deg))
    c = lambda deg: math.cos(math.radians(deg))
    ra = (317.269202 - 0.10927547 * t
          + 0.000068 * s(198.991226 + 19139.4819985 * t) + 0.000238 * s(226.292679 + 38280.8511281 * t)
          + 0.000052 * s(249.663391 + 57420.7251593 * t) + 0.000009 * s(266.183510 + 76560.6367950 * t)
          + 0.419057 * s(79.398797 + 0.5042615 * t))
    dec = (54.432516 - 0.05827105 * t
           + 0.000051 * c(122.433576 + 19139.9407476 * t) + 0.000141 * c(43.058401 + 38280.8753272 * t)
           + 0.000031 * c(57.663379 + 57420.7517205 * t) + 0.000005 * c(79.476401 + 76560.6495004 * t)
           + 1.591274 * c(166.325722 + 0.5042615 * t))
    w = (176.049863 + 350.891982443297 * d
         + 0.000145 * s(129.071773 + 19140.0328244 * t) + 0.000157 * s(36.352167 + 38281.0473591 * t)
         + 0.000040 * s(56.668646 + 57420.9295360 * t) + 0.000001 * s(67.364003 + 76560.2552215 * t)
         + 0.000001 * s(104.792680 + 95700.4387578 * t) + 0.584542 * s(95.391654 + 0.5042615 * t))
    return math.radians(ra), math.radians(dec), math.radians(w)


def rot_x(a):
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[1, 0, 0], [0, ca, sa], [0, -sa, ca]])


def rot_z(a):
    ca, sa = math.cos(a), math.sin(a)
    return np.array([[ca, sa, 0], [-sa, ca, 0], [0, 0, 1]])


def li2004(jd_tdb):
    """The rotation model of Li et al. 2004 (Seidelmann et al. 2002, W0 of Duxbury et al. 2002)."""
    d = jd_tdb - 2451545.0
    t = d / 36525.0
    return (math.radians(317.68143 - 0.1061 * t), math.radians(52.88650 - 0.0609 * t),
            math.radians(176.630 + 350.89198226 * d))


def body_matrix(jd_tdb, rotation):
    ra, dec, w = rotation(jd_tdb)
    return rot_z(w) @ rot_x(math.pi / 2 - dec) @ rot_z(math.pi / 2 + ra), ra, dec


def state(eph, name, jd):
    p, v = eph.position_and_velocity(name, jd)
    return np.asarray(p).ravel(), np.asarray(v).ravel() / 86400.0  # km, km/s (ICRF, SSB)


def sun_from_mars(eph, jd):
    pm, vm = state(eph, "mars", jd)
    ps, _ = state(eph, "sun", jd)
    geometric = ps - pm
    lt = 0.0
    for _ in range(5):
        ps_lt, _ = state(eph, "sun", jd - lt / 86400.0)
        rel = ps_lt - pm
        lt = np.linalg.norm(rel) / C_KM_S
    u = rel / np.linalg.norm(rel)
    beta = vm / C_KM_S
    # Stellar aberration by Mars' barycentric velocity, classical form (the relativistic one
    # differs by O(beta^2) ~ 6e-9 rad).
    apparent = (u + beta) / np.linalg.norm(u + beta)
    return geometric, apparent * np.linalg.norm(rel), pm - ps, vm - state(eph, "sun", jd)[1]


def geodetic_lat(x, y, z):
    p = math.hypot(x, y)
    e2 = 1 - (B_KM / A_KM) ** 2
    lat = math.atan2(z, p * (1 - e2))
    for _ in range(20):
        n = A_KM / math.sqrt(1 - e2 * math.sin(lat) ** 2)
        h = p / math.cos(lat) - n
        lat = math.atan2(z, p * (1 - e2 * n / (n + h)))
    return lat


def main():
    eph = Ephemeris(de421)
    print("# Made by crates/mars-frames/tests/reference/sun_de421.py (JPL DE421 via jplephem; IAU 2015 and li2004 rotations):")
    print("# python3 sun_de421.py > sun_de421.txt")
    print("# name utc rotation ls_deg subsolar_lat_ographic_deg subsolar_lat_ocentric_deg subsolar_lon_east_deg "
          "ltst_hours azimuth_deg elevation_deg heliocentric_distance_au aberration_deg")
    for (name, utc, lat_c, lon_e), (rot_name, rotation) in (
            (c, r) for c in CASES for r in (("iau2015", iau2015), ("li2004", li2004))):
        jd = utc_to_tdb_jd(utc)
        m, ra, dec = body_matrix(jd, rotation)
        geometric, apparent, r_mars, v_mars = sun_from_mars(eph, jd)
        pole = np.array([math.cos(dec) * math.cos(ra), math.cos(dec) * math.sin(ra), math.sin(dec)])
        h = np.cross(r_mars, v_mars)
        z = h / np.linalg.norm(h)
        x = np.cross(pole, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        ls = math.degrees(math.atan2(apparent @ y, apparent @ x)) % 360.0
        sb = m @ apparent
        su = sb / np.linalg.norm(sb)
        sub_lat_g = math.degrees(math.asin(su[2]))
        sub_lat_c = math.degrees(math.atan(math.tan(math.radians(sub_lat_g)) * (B_KM / A_KM) ** 2))
        sub_lon = math.degrees(math.atan2(su[1], su[0])) % 360.0
        ltst = (12.0 + (lon_e - sub_lon) / 15.0) % 24.0
        # Site on the ellipsoid at planetocentric latitude lat_c.
        phi, lam = math.radians(lat_c), math.radians(lon_e)
        r = A_KM * B_KM / math.sqrt((B_KM * math.cos(phi)) ** 2 + (A_KM * math.sin(phi)) ** 2)
        site = r * np.array([math.cos(phi) * math.cos(lam), math.cos(phi) * math.sin(lam), math.sin(phi)])
        gl = geodetic_lat(*site)
        up = np.array([math.cos(gl) * math.cos(lam), math.cos(gl) * math.sin(lam), math.sin(gl)])
        east = np.array([-math.sin(lam), math.cos(lam), 0.0])
        north = np.cross(up, east)
        to_sun = sb - site
        to_sun /= np.linalg.norm(to_sun)
        az = math.degrees(math.atan2(to_sun @ east, to_sun @ north)) % 360.0
        el = math.degrees(math.asin(to_sun @ up))
        ab = math.degrees(math.acos(min(1.0, geometric @ apparent / np.linalg.norm(geometric) / np.linalg.norm(apparent))))
        print(f"{name} {utc} {rot_name} {ls:.6f} {sub_lat_g:.6f} {sub_lat_c:.6f} {sub_lon:.6f} {ltst:.7f} {az:.6f} {el:.6f} "
              f"{np.linalg.norm(r_mars) / AU_KM:.9f} {ab:.6f}")


if __name__ == "__main__":
    main()

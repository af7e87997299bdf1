"""The mechanism-file format's text: the tables a file may have and the keys of each, with
what each means (``TABLES``, ``SCHEMA``). The reader, :mod:`derive.mechfile`, refuses any
other table or key, naming the nearest; the docs' mechanism-file reference
(docs/reference/mechanism-file.md) is generated from the same two by tools/docs_hooks.py,
so that the page and the reader cannot disagree.
"""

# The tables a file may have and what each holds, and the keys of each with what each
# means: the one source of truth for the reader (an unknown table or key is refused,
# naming the nearest) and for the reference page of the docs, which is generated from it.
# [defaults] and [gamma] hold names of the file's own (None). A description's "n joints:"
# says how the [coordinates] form (derive.multifile) gives the field.
TABLES = {
    "mechanism": "the mechanism's name (required)",
    "coordinates": "n joints only: the joint and passive coordinates' names; with this table every field of "
                   "[robot], [kinematics] and [passive] is a list (a vector) or a list of rows (a matrix)",
    "parameters": "the symbols of the expressions, known to the controller or not (required)",
    "robot": "the robot, H q'' + C(q, q') + G(q) + J(q)^T F = tau: H, C, G, or energies (required)",
    "kinematics": "where the robot holds the passive mechanism, x(q) (required)",
    "passive": "the passive mechanism, H_p x'' + C_p(x, x') + G_p(x) = F: H, C, G, or energies (required)",
    "switch": "zero or more contact switches, each an array entry [[switch]]: 1 where its guard holds, else 0",
    "defaults": "a finite number for every parameter: NAME = VALUE (required)",
    "gamma": "optional: the adaptive law's gain of a parameter group, by the group's name: \"d/m\" = 10.0 "
             "(any spelling of the product; groups without one get apfc.gains' rule)",
    "start": "n joints only: the default scenario of apfc simulate",
}
SCHEMA = {
    "mechanism": {
        "name": "a Python identifier of at most 64 characters: the generated module is <name>.py",
        "description": "optional: one printable line (at most 1000 characters), in the generated module's header",
    },
    "coordinates": {
        "q": "the joint coordinates' names, 1 to 4 identifiers; their rates are named <name>dot",
        "x": "the passive coordinates' names, as many as q (J = dx/dq is square)",
    },
    "parameters": {
        "known": "names of the parameters the controller knows (they may appear in x(q) and in Phi)",
        "unknown": "names of the parameters it does not know (they make up theta*)",
        "positive": "optional: names the derivation may assume > 0 (default: every parameter); their "
                    "defaults must be > 0",
        "units": "optional: a table NAME = \"UNIT\" of parameters' units, { m = \"kg\", k = \"N/m\" }, shown on "
                 "figures (a sweep's axes) and in run records",
    },
    "robot": {
        "H": "the inertia H(q), an expression in q and the parameters (n joints: a list of rows, symmetric)",
        "C": "the velocity forces C(q, q'), in q and qdot (not a matrix: the whole term; n joints: a list)",
        "G": "the position forces G(q), gravity (n joints: a list)",
        "kinetic": "instead of H, C, G: the kinetic energy (1/2) q'^T H(q) q' (Lagrange's equations build H, C, G)",
        "potential": "with kinetic: the potential energy U(q) (default 0), G = dU/dq",
        "dissipation": "with kinetic: the Rayleigh dissipation function D(q, q') (default 0), adding dD/dq' to C",
        "urdf": "instead of H, C, G or energies: the robot's URDF file (relative to this file), its parameters "
                "known; with [coordinates], one q per movable joint of the chain",
        "tip": "with urdf: the link the tool is fixed to (the chain runs from the base to it)",
        "base": "optional, with urdf: the chain's first link (default: the URDF's root)",
        "lock": "optional, with urdf: joints held at a value, { finger_joint = 0.02 } (their mimics too)",
        "tool_xyz": "optional, with urdf: the tool frame's origin in the tip link's frame, three numbers (m)",
        "tool_rpy": "optional, with urdf: the tool frame's roll, pitch, yaw in the tip link's frame (rad)",
        "parameters": "optional, with urdf: \"known\" (default: the URDF's numbers) or \"unknown\" (theta* also "
                      "holds the robot's base parameters and their products with the environment's groups)",
    },
    "kinematics": {
        "x": "the passive coordinate x(q), in q and known parameters only (n joints: a list, one per x); a URDF "
             "robot: \"position\" (the tool's, 3 numbers) or \"pose\" (and its rotation vector, 6)",
        "reference_rpy": "optional, a URDF robot's \"pose\": the orientation R_ref the rotation vector of "
                         "R_ref^T R(q) is measured from (roll, pitch, yaw; default the base's)",
        "q_range": "optional: the operating range [low, high] of q (n joints: one pair per joint): x(q) defined, "
                   "J invertible and derive's random points on it, a q0 outside it refused, the divergence watch's "
                   "rate scale from it",
        "joint": "optional: \"revolute\" (q in rad, tau in N m; the default) or \"prismatic\" (m, N) "
                 "(n joints: one for all, or a list)",
        "x_unit": "optional: the unit of the passive coordinate x, \"m\" (n joints: one for all, or a list); "
                  "default q's unit where x = +-q + const (J = +-1, or +-I), else none",
    },
    "passive": {
        "H": "the passive inertia H_p(x), in x and the parameters (n joints: a list of rows); positive",
        "C": "the passive velocity forces C_p(x, x'), in x and xdot (n joints: a list)",
        "G": "the passive position forces G_p(x), springs (n joints: a list)",
        "kinetic": "instead of H, C, G: the passive kinetic energy (1/2) x'^T H_p(x) x'",
        "potential": "with kinetic: the passive potential energy (default 0)",
        "dissipation": "with kinetic: the passive Rayleigh dissipation function (default 0)",
    },
    "switch": {
        "name": "the switch's symbol, usable in [robot] and [passive] (delta in the paper)",
        "guard": "a comparison of the passive coordinates with a threshold, \"x > L_r - L_m\": the switch is 1 where "
                 "it holds",
        "known": "optional: true if the controller measures the switch (it moves from theta* into Phi; "
                 "default false)",
        "description": "optional: one printable line",
    },
    "defaults": None,
    "gamma": None,
    "start": {
        "q0": "the initial joint coordinates, n finite numbers (inside q_range)",
        "qdot0": "the initial joint rates, n finite numbers",
        "F_d": "the desired force, n finite numbers",
    },
}

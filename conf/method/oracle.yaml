# Privileged reference planner: reads the true obstacle map, pose and goal; transmits nothing.
# Any field of wmcdt_cli.methods.oracle.OracleParams may be set here (units in the names).
name: oracle
label: oracle
cell_m: 1.0                    # planning grid resolution
margins_m: [1.5, 1.0, 0.6]     # horizontal clearances tried in order until a path exists
vertical_clearance_m: 1.0      # altitude kept above an overflown obstacle's top
cruise_below_ceiling_m: 0.0    # cruise altitude below world.z_max_m

# The parts of a LAMMPS or LIGGGHTS input deck that every comparison in
# scripts/bench/ shares: SI units, a periodic box read from a data file, the
# neighbour list rebuilt whenever a particle may have crossed the skin, and
# nve/sphere integration. Each script sources this file and appends its own
# thermo, run and dump lines.

# lammps_deck DATA SKIN DT PAIR [BEFORE_PAIR]: atom_style sphere up to the
# timestep. PAIR holds the pair_style and pair_coeff lines; BEFORE_PAIR
# optional lines between read_data and the pair style (e.g. a velocity).
lammps_deck() {
  cat <<IN
units           si
atom_style      sphere
boundary        p p p
newton          on
comm_modify     vel yes
read_data       $1
${5:+$5
}$4
neighbor        $2 bin
neigh_modify    delay 0 every 1 check yes
fix             integrate all nve/sphere
timestep        $3
IN
}

# liggghts_deck DATA SKIN DT KN KT GAMMA_N GAMMA_T MU PAIR_STYLE [FIXES]:
# atom_style granular with Hooke stiffness and absolute damping given per
# type pair (the study's Table 1 values), up to the timestep. FIXES: further
# property/global lines (cohesion), PAIR_STYLE the model after "gran".
liggghts_deck() {
  cat <<IN
atom_style      granular
atom_modify     map array
boundary        p p p
newton          off
communicate     single vel yes
units           si
read_data       $1
neighbor        $2 bin
neigh_modify    delay 0 every 1 check yes
fix m1 all property/global kn peratomtypepair 1 $4
fix m2 all property/global kt peratomtypepair 1 $5
fix m3 all property/global gamman_abs peratomtypepair 1 $6
fix m4 all property/global gammat_abs peratomtypepair 1 $7
fix m5 all property/global coefficientFriction peratomtypepair 1 $8
${10:+${10}
}pair_style      gran model $9
pair_coeff      * *
fix             integrate all nve/sphere
timestep        $3
IN
}

"""Vehicles: parameter sets, Pacejka tire and curriculum, reference bicycle ODE, MuJoCo car.

``load_car(name_or_path)`` gives a :class:`CarParams`; :mod:`mjrace.vehicle.tire` the magic
formula and eq. 4; :mod:`mjrace.vehicle.dynamics` eq. 2 as an ODE. The MuJoCo car
(:mod:`mjrace.vehicle.car_mjcf`) and its tire callback (:mod:`mjrace.vehicle.callback`) are
used through :class:`mjrace.World`.
"""

from mjrace.vehicle.params import CARS_DIR, CarParams, car_names, load_car

__all__ = ["CARS_DIR", "CarParams", "car_names", "load_car"]

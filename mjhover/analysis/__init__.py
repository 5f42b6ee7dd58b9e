"""One analysis of one insect: the body-fixed trim, period runs and the period map, the hover
limit cycle by shooting, the monodromy and Floquet report, Sun's averaged model, the
nonlinear validation, published reference results and headless flights.
"""

from coulomb_formation.cli import main

main()

from satpose.cli import main

main()

#include "lapreg/cli/commands.h"

int main(int argc, char** argv) { return lapreg::RunCli(argc, argv); }

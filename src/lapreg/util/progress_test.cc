#include "lapreg/util/progress.h"

#include <gtest/gtest.h>

#include <cmath>

namespace lapreg {
namespace {

TEST(Progress, ARateCountsOnlyTheItemsDoneSinceTheStart) {
  // A run resumed at 900 of 1000 that did 50 more in 10 s: 5 a second, 10 s left.
  const ProgressRate r = MeasureRate(900, 950, 1000, 10);
  EXPECT_DOUBLE_EQ(r.per_second, 5);
  EXPECT_DOUBLE_EQ(r.eta_seconds, 10);
  const ProgressRate fresh = MeasureRate(0, 250, 1000, 10);
  EXPECT_DOUBLE_EQ(fresh.per_second, 25);
  EXPECT_DOUBLE_EQ(fresh.eta_seconds, 30);
  // Nothing done yet, or no time passed: no rate, no ETA.
  EXPECT_TRUE(std::isnan(MeasureRate(900, 900, 1000, 10).eta_seconds));
  EXPECT_TRUE(std::isnan(MeasureRate(0, 10, 1000, 0).eta_seconds));
}

TEST(Progress, TheETAIsWhicheverBudgetEndsTheRunFirst) {
  // 25 a second, 30 s of items left: a 3-minute budget does not bind, a 20-second one does.
  const ProgressRate items = MeasureRate(0, 250, 1000, 10, 180);
  EXPECT_DOUBLE_EQ(items.eta_seconds, 30);
  EXPECT_FALSE(items.budget_binds);
  const ProgressRate budget = MeasureRate(0, 250, 1000, 10, 20);
  EXPECT_DOUBLE_EQ(budget.eta_seconds, 10);
  EXPECT_TRUE(budget.budget_binds);
  // Before any rate is known the budget still says when the run stops; past it, now.
  EXPECT_DOUBLE_EQ(MeasureRate(0, 0, 1000, 5, 65).eta_seconds, 60);
  EXPECT_DOUBLE_EQ(MeasureRate(0, 10, 1000, 70, 65).eta_seconds, 0);
  // A run that only its budget ends (fit-agent's stages).
  const ProgressRate open = MeasureRate(0, 250, kNoTotal, 10, 60);
  EXPECT_DOUBLE_EQ(open.eta_seconds, 50);
  EXPECT_TRUE(open.budget_binds);
}

TEST(Progress, DurationsReadAsHoursMinutesOrSeconds) {
  EXPECT_EQ(FormatDuration(12.4), "12s");
  EXPECT_EQ(FormatDuration(185), "3m05s");
  EXPECT_EQ(FormatDuration(3720), "1h02m");
  EXPECT_EQ(FormatDuration(NAN), "?");
  EXPECT_EQ(FormatDuration(-1), "?");
}

}  // namespace
}  // namespace lapreg
